// SPDX-License-Identifier: GPL-3.0-or-later
#include "common/atomic_file.h"

#include <fcntl.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <fmt/format.h>

#include "common/error.h"

namespace filogen {
namespace {
std::string errno_text() { return std::strerror(errno); }

void fsync_path(const std::filesystem::path& p, int flags) {
  const int fd = ::open(p.c_str(), flags);
  if (fd < 0) throw IoError(fmt::format("cannot open '{}' to sync it: {}", p.string(), errno_text()));
  const int rc = ::fsync(fd);
  const int saved = errno;
  ::close(fd);
  if (rc != 0) throw IoError(fmt::format("cannot sync '{}' to disk: {}", p.string(), std::strerror(saved)));
}
}  // namespace

std::filesystem::path temporary_path(const std::filesystem::path& final_path) {
  return std::filesystem::path(final_path.string() + ".tmp");
}

void fsync_file(const std::filesystem::path& file) { fsync_path(file, O_RDONLY); }

void rename_file(const std::filesystem::path& tmp, const std::filesystem::path& final_path) {
  if (::rename(tmp.c_str(), final_path.c_str()) != 0)
    throw IoError(fmt::format("cannot rename '{}' to '{}': {}", tmp.string(), final_path.string(), errno_text()));
}

void commit_file(const std::filesystem::path& tmp, const std::filesystem::path& final_path) {
  rename_file(tmp, final_path);
  const auto dir = final_path.has_parent_path() ? final_path.parent_path() : std::filesystem::path(".");
  fsync_path(dir, O_RDONLY | O_DIRECTORY);
}

void write_file_atomically(const std::filesystem::path& final_path, std::string_view contents) {
  const auto tmp = temporary_path(final_path);
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0) throw IoError(fmt::format("cannot create '{}': {}", tmp.string(), errno_text()));
  std::size_t done = 0;
  while (done < contents.size()) {
    const ssize_t n = ::write(fd, contents.data() + done, contents.size() - done);
    if (n < 0) {
      if (errno == EINTR) continue;
      const std::string why = errno_text();
      ::close(fd);
      ::unlink(tmp.c_str());
      throw IoError(fmt::format("cannot write '{}': {}", final_path.string(), why));
    }
    done += static_cast<std::size_t>(n);
  }
  if (::fsync(fd) != 0 || ::close(fd) != 0) {
    const std::string why = errno_text();
    ::unlink(tmp.c_str());
    throw IoError(fmt::format("cannot write '{}' to disk: {}", final_path.string(), why));
  }
  try {
    commit_file(tmp, final_path);
  } catch (...) {
    ::unlink(tmp.c_str());
    throw;
  }
}

}  // namespace filogen
