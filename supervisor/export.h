// SPDX-License-Identifier: GPL-3.0-or-later
// `filogen export OUT --format ctc|bbbc046 -o DIR` (issue #7 part 3; docs/ground_truth.md).
//   ctc:     DIR/01/tNNN.tif, DIR/01_GT/SEG/man_segNNN.tif, DIR/01_GT/TRA/man_trackNNN.tif,
//            DIR/01_GT/TRA/man_track.txt ("L B E P" lines), DIR/labels.csv (CTC label → filopodium,
//            branch, mother branch, BBBC046 label)
//   bbbc046: DIR/img_tNNN.tif, DIR/mask_tNNN.tif (0 background, 50 body, 100·k + j branches)
// Images come from steps/NNNN/image.h5, masks from OUT/masks (written first when missing).
#pragma once
#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

namespace filogen::supervisor {

enum class ExportFormat { ctc, bbbc046 };

/// "ctc" or "bbbc046"; throws UsageError otherwise.
ExportFormat export_format_from_name(const std::string& name);

struct ExportOptions {
  std::filesystem::path run;   ///< completed run folder OUT
  std::filesystem::path dest;  ///< DIR
  ExportFormat format = ExportFormat::ctc;
  bool force = false;          ///< allow a non-empty DIR (the exported entries are replaced)
};

/// Exports a completed run. Throws InputError for an incomplete run (naming the first missing
/// step and module), UsageError for a non-empty DIR without force, IoError.
void export_run(const ExportOptions& options);

/// One track of man_track.txt.
struct CtcTrack {
  std::int64_t label = 0, begin = 0, end = 0, parent = 0;
};

/// Reads DIR/01_GT/TRA/man_track.txt. Throws InputError for a malformed line.
std::vector<CtcTrack> read_man_track(const std::filesystem::path& file);

/// Checks a CTC dataset folder (the one holding 01 and 01_GT): man_track.txt lines are unique
/// labels ≥ 1 with 0 ≤ B ≤ E; P = 0 or the label of a track with E_P < B; for every frame t, the
/// labels in man_trackNNN.tif are exactly the tracks with B ≤ t ≤ E; every frame has an image
/// and SEG mask of the same shape. Returns the problems found (empty when valid).
std::vector<std::string> validate_ctc(const std::filesystem::path& dir);

}  // namespace filogen::supervisor
