// SPDX-License-Identifier: GPL-3.0-or-later
// Per-frame previews of a completed run (issue #7 part 4): OUT/previews/mip_tNNN.png, an 8-bit
// RGB PNG of width 2·nx and height ny per frame:
//   left half   maximum-intensity projection along z of OUT/images/tNNN.tif, contrast-stretched
//               linearly between the 0.1 and 99.9 percentiles of that projection (nearest rank),
//               grey (R = G = B)
//   right half  the label of the topmost non-zero voxel along z (largest z index) of
//               OUT/masks/mask_tNNN.tif: background black, body (50) grey (128,128,128), every
//               other label its palette_colour(); left out (width nx) when masks/ is missing or
//               the mask's (ny, nx) differ from the image's
// Pixels are square (the camera grid is isotropic in x/y), so no resampling. Deterministic (no
// tIME chunk, fixed compression), each file written atomically.
#pragma once
#include <array>
#include <cstdint>
#include <filesystem>

namespace filogen::supervisor {

/// Colour of a mask label in the previews: 0 → black, 50 (body) → (128,128,128), any other label
/// → the fully saturated hue (label · 137.507764°) mod 360° (golden angle) at value 1, saturation 0.8.
std::array<std::uint8_t, 3> palette_colour(std::uint16_t label);

/// Writes OUT/previews/mip_tNNN.png for frames 0, 1, ... while OUT/images/tNNN.tif exists
/// (OUT/previews is emptied first). Never throws: previews are conveniences, the run's data is
/// already complete, so a frame that cannot be read or written (including a full disk) is
/// logged as a warning naming the file and skipped. Returns the number of previews written.
std::int64_t write_previews(const std::filesystem::path& out);

}  // namespace filogen::supervisor
