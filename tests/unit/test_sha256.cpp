// SPDX-License-Identifier: GPL-3.0-or-later
// SHA-256 against the FIPS 180-4 / NIST CAVP test vectors and padding-boundary lengths.
#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "common/error.h"
#include "common/sha256.h"
#include "tests/support/temp_dir.h"

namespace fs = std::filesystem;
using filogen::InputError;
using filogen::Sha256;
using filogen::sha256_file;
using filogen::sha256_hex;

namespace {

// FIPS 180-4 examples (NIST "SHA256.pdf" and "SHA2_Additional.pdf").
constexpr const char* kEmpty = "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855";
constexpr const char* kAbc = "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad";
constexpr const char* k448Bits = "248d6a61d20638b8e5c026930c3e6039a33ce45964ff2167f6ecedd419db06c1";
constexpr const char* k896Bits = "cf5b16a778af8380036ce59e7b0492370b249b11e8f07a51afac45037afee9d1";
constexpr const char* kMillionA = "cdc76e5c9914fb9281a1c7e284d73e67f1809a48a497200e046d39ccc7112cd0";
constexpr std::size_t kMillion = 1000000;

using filogen::testing::TempDir;

void write_bytes(const fs::path& file, const std::string& bytes) {
  std::ofstream out(file, std::ios::binary);
  out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
}

}  // namespace

TEST(Sha256, EmptyString) { EXPECT_EQ(sha256_hex(""), kEmpty); }

TEST(Sha256, Abc) { EXPECT_EQ(sha256_hex("abc"), kAbc); }

TEST(Sha256, TwoBlockMessage448Bits) {
  EXPECT_EQ(sha256_hex("abcdbcdecdefdefgefghfghighijhijkijkljklmklmnlmnomnopnopq"), k448Bits);
}

TEST(Sha256, Message896Bits) {
  EXPECT_EQ(sha256_hex("abcdefghbcdefghicdefghijdefghijkefghijklfghijklmghijklmnhijklmnoijklmnopjklmnopqklmnopqrlmnopq"
                       "rsmnopqrstnopqrstu"),
            k896Bits);
}

TEST(Sha256, OneMillionAInOneUpdate) { EXPECT_EQ(sha256_hex(std::string(kMillion, 'a')), kMillionA); }

TEST(Sha256, OneMillionAInChunksOfVariousSizes) {
  // Chunk sizes that straddle the 64-byte block and the 56-byte padding boundary.
  for (std::size_t chunk : {1, 3, 55, 56, 63, 64, 65, 127, 1000, 4096, 999999}) {
    Sha256 h;
    const std::string piece(chunk, 'a');
    std::size_t done = 0;
    while (done < kMillion) {
      const std::size_t n = std::min(chunk, kMillion - done);
      h.update(piece.data(), n);
      done += n;
    }
    EXPECT_EQ(h.hex_digest(), kMillionA) << "chunk size " << chunk;
  }
}

TEST(Sha256, PaddingBoundaryLengths) {
  // Reference digests from Python's hashlib.sha256(b"a" * n), an independent implementation.
  const std::pair<std::size_t, const char*> cases[] = {
      {55, "9f4390f8d30c2dd92ec9f095b65e2b9ae9b0a925a5258e241c9f1e910f734318"},
      {56, "b35439a4ac6f0948b6d6f9e3c6af0f5f590ce20f1bde7090ef7970686ec6738a"},
      {57, "f13b2d724659eb3bf47f2dd6af1accc87b81f09f59f2b75e5c0bed6589dfe8c6"},
      {63, "7d3e74a05d7db15bce4ad9ec0658ea98e3f06eeecf16b4c6fff2da457ddc2f34"},
      {64, "ffe054fe7ae0cb6dc65c3af9b61d5209f439851db43d0ba5997337df154668eb"},
      {65, "635361c48bb9eab14198e76ea8ab7f1a41685d6ad62aa9146d301d4f17eb0ae0"},
      {119, "31eba51c313a5c08226adf18d4a359cfdfd8d2e816b13f4af952f7ea6584dcfb"},
      {120, "2f3d335432c70b580af0e8e1b3674a7c020d683aa5f73aaaedfdc55af904c21c"},
  };
  for (const auto& [n, digest] : cases) EXPECT_EQ(sha256_hex(std::string(n, 'a')), digest) << n << " bytes";
}

TEST(Sha256, BinaryBytesIncludingZeros) {
  // hashlib.sha256(bytes(range(256)) * 10)
  std::string bytes;
  for (int rep = 0; rep < 10; ++rep)
    for (int b = 0; b < 256; ++b) bytes.push_back(static_cast<char>(b));
  EXPECT_EQ(sha256_hex(bytes), "e392378f849d67bbb1a7bbec84f1098ae3faa751049c009a850130ce6073d91a");
}

TEST(Sha256, DigestIsLowercaseHexOf64Characters) {
  const std::string d = sha256_hex("filogen");
  ASSERT_EQ(d.size(), 64u);
  for (char c : d) EXPECT_TRUE((c >= '0' && c <= '9') || (c >= 'a' && c <= 'f')) << d;
}

TEST(Sha256, TheShaExtensionsGiveThePortableCompressionFunction) {
  // The digests above run on the SHA extensions where the CPU has them; this compares the two
  // compression functions directly on random blocks (skipped where there are no extensions).
  std::vector<std::uint8_t> data(64 * 37);
  std::uint64_t x = 0x9e3779b97f4a7c15ull;
  for (auto& b : data) b = static_cast<std::uint8_t>((x = x * 6364136223846793005ull + 1442695040888963407ull) >> 56);
  for (std::size_t blocks : {std::size_t{1}, std::size_t{2}, std::size_t{37}}) {
    std::uint32_t portable[8] = {1, 2, 3, 4, 5, 6, 7, 0xffffffffu}, accelerated[8];
    std::copy(portable, portable + 8, accelerated);
    filogen::detail::sha256_blocks_portable(portable, data.data(), blocks);
    if (!filogen::detail::sha256_blocks_sha_extensions(accelerated, data.data(), blocks))
      GTEST_SKIP() << "this CPU has no SHA extensions";
    EXPECT_TRUE(std::equal(portable, portable + 8, accelerated)) << blocks << " blocks";
  }
}

TEST(Sha256File, EqualsHashOfContent) {
  TempDir dir;
  const fs::path file = dir.path() / "data.bin";
  std::string content;
  // Larger than the 1 MiB read buffer of sha256_file, so several reads are needed.
  for (std::size_t i = 0; i < (1u << 20) + 12345; ++i) content.push_back(static_cast<char>((i * 131) % 251));
  write_bytes(file, content);
  EXPECT_EQ(sha256_file(file), sha256_hex(content));
}

TEST(Sha256File, EmptyFile) {
  TempDir dir;
  const fs::path file = dir.path() / "empty";
  write_bytes(file, "");
  EXPECT_EQ(sha256_file(file), kEmpty);
}

TEST(Sha256File, MillionAFile) {
  TempDir dir;
  const fs::path file = dir.path() / "a.txt";
  write_bytes(file, std::string(kMillion, 'a'));
  EXPECT_EQ(sha256_file(file), kMillionA);
}

TEST(Sha256File, MissingFileThrowsInputErrorNamingIt) {
  TempDir dir;
  const fs::path file = dir.path() / "does-not-exist.bin";
  try {
    sha256_file(file);
    FAIL() << "expected InputError";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find(file.string()), std::string::npos) << e.what();
    EXPECT_EQ(e.code(), filogen::ExitCode::bad_input);
  }
}

TEST(Sha256File, FolderThrowsInputError) {
  // A folder opens as a stream on Linux but cannot be read: it has no content to hash.
  TempDir dir;
  EXPECT_THROW(sha256_file(dir.path()), InputError);
}
