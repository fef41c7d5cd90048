#pragma once
// Writes arrays as NumPy .npy files (format version 1.0: magic, a little-endian uint16 header
// length, a Python-literal header padded so that the data starts at a multiple of 64 bytes,
// then the raw row-major data). numpy.load reads them unchanged.

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include "absl/status/status.h"

namespace don::client {

/// The .npy header for a C-order array of `shape` with dtype `descr` (e.g. "<f4").
std::string NpyHeader(const std::string& descr, const std::vector<int64_t>& shape);

/// Writes `data` (prod(shape) little-endian float32 values, row-major) to `path`.
/// INVALID_ARGUMENT if data.size() is not prod(shape) * 4 bytes; INTERNAL if the file cannot be
/// written (naming the path).
absl::Status WriteNpyFloat32(const std::filesystem::path& path, const std::string& data,
                             const std::vector<int64_t>& shape);

}  // namespace don::client
