// SPDX-License-Identifier: GPL-3.0-or-later
// Atomic replacement of files: write `X.tmp`, fsync it, rename it over `X`, fsync the folder.
// A crash or a full disk at any point leaves either the old `X` or the new one, never a
// half-written `X`.
#pragma once
#include <filesystem>
#include <string_view>

namespace filogen {

/// The temporary name used while `final_path` is being written: "<final_path>.tmp".
std::filesystem::path temporary_path(const std::filesystem::path& final_path);
/// Flushes a written file to disk. Throws IoError.
void fsync_file(const std::filesystem::path& file);
/// Renames `tmp` over `final_path` and fsyncs the folder. Throws IoError.
void commit_file(const std::filesystem::path& tmp, const std::filesystem::path& final_path);
/// Renames `tmp` over `final_path` without syncing the folder: atomic all the same (after a
/// crash `final_path` is the old file, or missing, or the complete new one), but the rename may
/// be undone by a crash within the file system's next commit (ext4: 5 s). For outputs whose
/// record elsewhere is checked against the file (the run manifest's hashes). Throws IoError.
void rename_file(const std::filesystem::path& tmp, const std::filesystem::path& final_path);
/// Writes `contents` to `final_path` atomically. Throws IoError (the old file stays intact).
void write_file_atomically(const std::filesystem::path& final_path, std::string_view contents);

}  // namespace filogen
