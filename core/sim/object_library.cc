#include "core/sim/object_library.h"

#include <algorithm>
#include <array>
#include <cctype>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <exception>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <random>
#include <sstream>
#include <unordered_map>
#include <utility>

#include "absl/status/status.h"
#include "absl/strings/ascii.h"
#include "absl/strings/match.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "absl/strings/str_split.h"
#include "assimp/IOStream.hpp"
#include "assimp/IOSystem.hpp"
#include "assimp/Importer.hpp"
#include "assimp/material.h"
#include "assimp/postprocess.h"
#include "assimp/scene.h"
#include "core/common/status_macros.h"
#include "core/sim/zip_archive.h"
#include "opencv2/imgcodecs.hpp"
#include "opencv2/imgproc.hpp"

namespace don::sim {
namespace {

// ---------------------------------------------------------------------------------------------
// The curated list.

enum class Source { kSweetHome3d, kMujoco, kAssimp };
enum class Pattern { kNone, kChecker, kStripes, kNoise };

/// One curated object. For Sweet Home 3D, `file` is the catalog and `model` the catalog id;
/// for the other sources, `file` is the model path relative to the package folder.
struct CuratedObject {
  const char* name;
  const char* category;
  Source source;
  const char* file;
  const char* model = "";
  /// Sweet Home 3D: factor on the catalog size (1 = as the catalog says). Other sources: metres
  /// per model unit, unless `largest_extent_m` > 0.
  double scale = 1.0;
  /// Other sources: the model is scaled uniformly so that its largest extent is this (metres).
  double largest_extent_m = 0.0;
  /// Other sources: rotation applied to the y-up model first (row-major 3x3), or "".
  const char* rotation = "";
  /// Other sources: texture image for all materials (relative to the package folder), or "".
  const char* texture = "";
  /// A procedural texture replacing the model's own appearance (for colour-only models).
  Pattern pattern = Pattern::kNone;
  /// Keep only the +x shoe of a pair (the connected parts whose centroid lies at x > 0 in O),
  /// re-centred, at the catalog's scale. Every shoe model of the catalogs is a mirrored pair of
  /// one mesh, so a scene of pairs always holds two copies of every point; a single shoe makes
  /// "this one shoe" (specific mode in clutter) well defined.
  bool single = false;
};

constexpr const char* kScopia = "Scopia.sh3f";
constexpr const char* kCc0 = "BlendSwap-CC-0.sh3f";
constexpr const char* kCcBy = "BlendSwap-CC-BY.sh3f";
constexpr const char* kKator = "KatorLegaz.sh3f";
constexpr Source kSh3d = Source::kSweetHome3d;

// Catalog sizes (width x depth x height, cm) are quoted from the catalogs for reference.
const CuratedObject kCuratedObjects[] = {
    // Shoes.
    {"sneakers", "shoe", kSh3d, kScopia, "Scopia#sneakers"},        // 28x36x12, image
    {"slippers", "shoe", kSh3d, kCc0, "Blend Swap CC-0#slippers"},  // 24x28x6
    {"bootie", "shoe", kSh3d, kCc0, "Blend Swap CC-0#bootie"},      // 21x27x17
    {"woman_shoes", "shoe", kSh3d, kScopia, "Scopia#woman_shoes"},  // 24x28x16
    {"mocassin", "shoe", kSh3d, kScopia, "Scopia#mocassin"},        // 22x28x11, rotated
    {"slippers_checker", "shoe", kSh3d, kCc0, "Blend Swap CC-0#slippers", 1, 0, "", "",
     Pattern::kChecker},
    {"bootie_noise", "shoe", kSh3d, kCc0, "Blend Swap CC-0#bootie", 1, 0, "", "", Pattern::kNoise},
    {"woman_shoes_stripes", "shoe", kSh3d, kScopia, "Scopia#woman_shoes", 1, 0, "", "",
     Pattern::kStripes},
    {"mocassin_noise", "shoe", kSh3d, kScopia, "Scopia#mocassin", 1, 0, "", "", Pattern::kNoise},
    // Single shoes: the +x shoe of each pair.
    {"sneakers_single", "shoe", kSh3d, kScopia, "Scopia#sneakers", 1, 0, "", "", Pattern::kNone,
     true},
    {"slippers_single", "shoe", kSh3d, kCc0, "Blend Swap CC-0#slippers", 1, 0, "", "",
     Pattern::kNone, true},
    {"bootie_single", "shoe", kSh3d, kCc0, "Blend Swap CC-0#bootie", 1, 0, "", "", Pattern::kNone,
     true},
    {"woman_shoes_single", "shoe", kSh3d, kScopia, "Scopia#woman_shoes", 1, 0, "", "",
     Pattern::kNone, true},
    {"mocassin_single", "shoe", kSh3d, kScopia, "Scopia#mocassin", 1, 0, "", "", Pattern::kNone,
     true},
    // Hats, caps and helmets.
    {"cap", "hat", kSh3d, kScopia, "Scopia#casquette"},  // 24x33x15, image
    {"helmet", "hat", kSh3d, kScopia, "Scopia#casque"},  // 26x38x30, image
    {"hat", "hat", kSh3d, kScopia, "Scopia#chapeau"},    // 36x42x15
    {"hat_stripes", "hat", kSh3d, kScopia, "Scopia#chapeau", 1, 0, "", "", Pattern::kStripes},
    // Mugs and cups.
    {"mug", "mug", Source::kMujoco, "mug/mug.obj", "", 0.01, 0, "", "mug/mug.png"},  // image
    {"cup", "mug", kSh3d, kScopia, "Scopia#cup"},                             // 12x12x7, image
    {"coffee_mug", "mug", kSh3d, kKator, "Kator Legaz#coffee-mug"},           // 9x12x11
    {"coffee_cup", "mug", kSh3d, kCc0, "Blend Swap CC-0#caffe_final"},        // 10x10x4
    {"coffee_cup_tall", "mug", kSh3d, kCcBy, "Blend Swap CC-BY#coffee_cup"},  // 9x9x13
    {"coffee_mug_noise", "mug", kSh3d, kKator, "Kator Legaz#coffee-mug", 1, 0, "", "",
     Pattern::kNoise},
    // Plush toys and dolls.
    {"teddy_bear", "plush", kSh3d, kCc0, "Blend Swap CC-0#teddyBear"},  // 33x22x32, image
    {"doll", "plush", kSh3d, kScopia, "Scopia#doll"},                   // 14x12x16, image
    {"rabbit", "plush", kSh3d, kScopia, "Scopia#rabbit", 0.6},          // 18x41x43 x0.6, image
    // Toys.
    {"wood_toy", "toy", kSh3d, kCc0, "Blend Swap CC-0#woodToy"},             // 8x6x12, image
    {"cat", "toy", kSh3d, kScopia, "Scopia#cat", 0.6},                       // 23x34x46 x0.6, image
    {"chicken", "toy", kSh3d, kCc0, "Blend Swap CC-0#chicken", 0.6},         // 24x33x46 x0.6, image
    {"basketball", "toy", kSh3d, kCc0, "Blend Swap CC-0#basketball"},        // 24 diameter, image
    {"toy_train", "toy", kSh3d, kCcBy, "Blend Swap CC-BY#toyTrain"},         // 30x12x10, image
    {"toy_car", "toy", kSh3d, kCcBy, "Blend Swap CC-BY#carrito-de-madera"},  // 13x27x13
    {"rubiks_cube", "toy", kSh3d, kCcBy, "Blend Swap CC-BY#rubix2"},         // 6x6x6
    {"duck", "toy", Source::kAssimp, "Collada/duck.dae", "", 1, 0.12},       // image (TGA)
    {"spider", "toy", Source::kAssimp, "OBJ/spider.obj", "", 1, 0.15},       // image
    {"milk_truck", "toy", Source::kAssimp, "glTF/CesiumMilkTruck/CesiumMilkTruck.gltf", "", 1,
     0.2},  // image
    // Kitchen.
    {"bread", "kitchen", kSh3d, kCc0, "Blend Swap CC-0#bread"},            // 22x15x8, image
    {"hamburger", "kitchen", kSh3d, kCcBy, "Blend Swap CC-BY#hamburger"},  // 11x11x9, image
    {"cupcake", "kitchen", kSh3d, kCc0, "Blend Swap CC-0#cupcake"},        // 6x6x8, image
    {"milk_carton", "kitchen", kSh3d, kCc0, "Blend Swap CC-0#tetrapak"},   // 10x10x27, image
    {"pottery", "kitchen", kSh3d, kScopia, "Scopia#pottery"},              // 11x11x9, image
    {"sugar_box", "kitchen", kSh3d, kScopia, "Scopia#sugar"},              // 10x10x10, image
    {"teapot", "kitchen", kSh3d, kScopia, "Scopia#teapot"},                // 22x15x21, image
    {"creamer", "kitchen", kSh3d, kScopia, "Scopia#creamer"},              // 12x8x9, image
    {"apples", "kitchen", kSh3d, kScopia, "Scopia#apples"},                // 26x26x16, image
    // Other.
    {"glove", "other", kSh3d, kScopia, "Scopia#gant-textured"},    // 15x27x6, image
    {"camera", "other", kSh3d, kScopia, "Scopia#basic_camera"},    // 10x2x6, image
    {"joystick", "other", kSh3d, kScopia, "Scopia#ps4-joystick"},  // 16x11x6, image
};

const char* PatternName(Pattern pattern) {
  switch (pattern) {
    case Pattern::kChecker:
      return "checker";
    case Pattern::kStripes:
      return "stripes";
    case Pattern::kNoise:
      return "noise";
    case Pattern::kNone:
      break;
  }
  return "none";
}

// ---------------------------------------------------------------------------------------------
// Small helpers.

bool IsImageFile(const std::string& path) {
  const std::string lower = absl::AsciiStrToLower(path);
  for (const char* ext : {".png", ".jpg", ".jpeg", ".bmp", ".gif", ".tga", ".tif", ".tiff"}) {
    if (absl::EndsWith(lower, ext)) return true;
  }
  return false;
}

/// '/'-separated, without "." and with "dir/.." collapsed; backslashes become '/'.
std::string NormalizePath(std::string path) {
  std::replace(path.begin(), path.end(), '\\', '/');
  const bool absolute = !path.empty() && path[0] == '/';
  std::vector<std::string> parts;
  for (absl::string_view part : absl::StrSplit(path, '/', absl::SkipEmpty())) {
    if (part == ".") continue;
    if (part == ".." && !parts.empty() && parts.back() != "..") {
      parts.pop_back();
      continue;
    }
    parts.emplace_back(part);
  }
  return absl::StrCat(absolute ? "/" : "", absl::StrJoin(parts, "/"));
}

std::string DirectoryOf(const std::string& path) {
  const size_t slash = path.find_last_of('/');
  return slash == std::string::npos ? std::string() : path.substr(0, slash);
}

std::string JoinPath(const std::string& directory, const std::string& relative) {
  if (directory.empty() || (!relative.empty() && relative[0] == '/')) {
    return NormalizePath(relative);
  }
  return NormalizePath(absl::StrCat(directory, "/", relative));
}

absl::StatusOr<Eigen::Matrix3f> ParseRotation(const std::string& text) {
  std::vector<std::string> tokens = absl::StrSplit(text, ' ', absl::SkipWhitespace());
  Eigen::Matrix3f rotation;
  bool ok = tokens.size() == 9;
  for (int i = 0; ok && i < 9; ++i) {
    ok = absl::SimpleAtof(tokens[static_cast<size_t>(i)], &rotation(i / 3, i % 3));
  }
  if (!ok) {
    return absl::InvalidArgumentError(absl::StrCat("modelRotation '", text, "' is not 9 numbers"));
  }
  return rotation;
}

/// FNV-1a: a seed that is the same on every platform and run.
uint32_t StableHash(const std::string& text) {
  uint32_t hash = 2166136261u;
  for (unsigned char c : text) {
    hash ^= c;
    hash *= 16777619u;
  }
  return hash;
}

size_t EditDistance(const std::string& a, const std::string& b) {
  std::vector<size_t> row(b.size() + 1);
  for (size_t j = 0; j <= b.size(); ++j) row[j] = j;
  for (size_t i = 1; i <= a.size(); ++i) {
    size_t diagonal = row[0];
    row[0] = i;
    for (size_t j = 1; j <= b.size(); ++j) {
      const size_t above = row[j];
      row[j] = std::min({row[j] + 1, row[j - 1] + 1, diagonal + (a[i - 1] == b[j - 1] ? 0 : 1)});
      diagonal = above;
    }
  }
  return row[b.size()];
}

absl::StatusOr<std::string> ReadDiskFile(const std::string& path) {
  std::ifstream stream(path, std::ios::binary);
  if (!stream) return absl::NotFoundError(absl::StrCat("cannot open '", path, "'"));
  std::ostringstream bytes;
  bytes << stream.rdbuf();
  if (stream.bad()) return absl::DataLossError(absl::StrCat("cannot read '", path, "'"));
  return bytes.str();
}

// ---------------------------------------------------------------------------------------------
// Java .properties files (PluginFurnitureCatalog.properties): ISO-8859-1 with \uXXXX escapes,
// '\' line continuations, '#'/'!' comments, key and value separated by '=', ':' or blanks.

void AppendUtf8(uint32_t code_point, std::string* out) {
  if (code_point < 0x80) {
    out->push_back(static_cast<char>(code_point));
  } else if (code_point < 0x800) {
    out->push_back(static_cast<char>(0xC0 | (code_point >> 6)));
    out->push_back(static_cast<char>(0x80 | (code_point & 0x3F)));
  } else {
    out->push_back(static_cast<char>(0xE0 | (code_point >> 12)));
    out->push_back(static_cast<char>(0x80 | ((code_point >> 6) & 0x3F)));
    out->push_back(static_cast<char>(0x80 | (code_point & 0x3F)));
  }
}

/// Unescapes one logical line's key or value (Latin-1 bytes in, UTF-8 out).
std::string UnescapeProperty(absl::string_view text) {
  std::string out;
  for (size_t i = 0; i < text.size(); ++i) {
    unsigned char c = static_cast<unsigned char>(text[i]);
    if (c == '\\' && i + 1 < text.size()) {
      const char next = text[++i];
      uint32_t code_point = 0;
      if (next == 'u' && i + 4 < text.size() &&
          absl::SimpleHexAtoi(text.substr(i + 1, 4), &code_point)) {
        AppendUtf8(code_point, &out);
        i += 4;
        continue;
      }
      switch (next) {
        case 't':
          out.push_back('\t');
          break;
        case 'n':
          out.push_back('\n');
          break;
        case 'r':
          out.push_back('\r');
          break;
        case 'f':
          out.push_back('\f');
          break;
        default:
          AppendUtf8(static_cast<unsigned char>(next), &out);
      }
      continue;
    }
    AppendUtf8(c, &out);
  }
  return out;
}

std::unordered_map<std::string, std::string> ParseProperties(const std::string& text) {
  std::unordered_map<std::string, std::string> properties;
  std::vector<absl::string_view> lines = absl::StrSplit(text, '\n');
  std::string logical;
  for (size_t i = 0; i < lines.size(); ++i) {
    absl::string_view line = absl::StripLeadingAsciiWhitespace(lines[i]);
    if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
    if (logical.empty() && (line.empty() || line[0] == '#' || line[0] == '!')) continue;
    // An odd number of trailing backslashes continues the line.
    size_t backslashes = 0;
    while (backslashes < line.size() && line[line.size() - 1 - backslashes] == '\\') {
      ++backslashes;
    }
    if (backslashes % 2 == 1) {
      line.remove_suffix(1);
      absl::StrAppend(&logical, line);
      continue;
    }
    absl::StrAppend(&logical, line);
    // Split key and value at the first unescaped separator.
    size_t key_end = 0;
    while (key_end < logical.size()) {
      const char c = logical[key_end];
      if (c == '\\') {
        key_end += 2;
        continue;
      }
      if (c == '=' || c == ':' || c == ' ' || c == '\t') break;
      ++key_end;
    }
    key_end = std::min(key_end, logical.size());
    size_t value_begin = key_end;
    while (value_begin < logical.size() &&
           (logical[value_begin] == ' ' || logical[value_begin] == '\t')) {
      ++value_begin;
    }
    if (value_begin < logical.size() &&
        (logical[value_begin] == '=' || logical[value_begin] == ':')) {
      ++value_begin;
      while (value_begin < logical.size() &&
             (logical[value_begin] == ' ' || logical[value_begin] == '\t')) {
        ++value_begin;
      }
    }
    absl::string_view whole(logical);
    properties[UnescapeProperty(whole.substr(0, key_end))] =
        UnescapeProperty(whole.substr(value_begin));
    logical.clear();
  }
  return properties;
}

// ---------------------------------------------------------------------------------------------
// File access for Assimp and for textures: a zip archive or the local file system.

class FileReader {
 public:
  virtual ~FileReader() = default;
  virtual bool Exists(const std::string& path) const = 0;
  virtual absl::StatusOr<std::string> Read(const std::string& path) const = 0;
  /// A human-readable location for messages.
  virtual std::string Describe(const std::string& path) const = 0;
};

class ZipFileReader : public FileReader {
 public:
  explicit ZipFileReader(std::shared_ptr<const ZipArchive> archive) : archive_(std::move(archive)) {
    for (const std::string& name : archive_->EntryNames()) {
      by_lowercase_name_.emplace(absl::AsciiStrToLower(name), name);
    }
  }
  bool Exists(const std::string& path) const override { return !Resolve(path).empty(); }
  absl::StatusOr<std::string> Read(const std::string& path) const override {
    const std::string entry = Resolve(path);
    if (entry.empty()) {
      return absl::NotFoundError(
          absl::StrCat("no entry '", path, "' in zip archive '", archive_->path(), "'"));
    }
    return archive_->Read(entry);
  }
  std::string Describe(const std::string& path) const override {
    return absl::StrCat(archive_->path(), ":", path);
  }

 private:
  /// The entry's exact name, trying a case-insensitive match (models made on Windows); "" if none.
  std::string Resolve(const std::string& path) const {
    const std::string normalized = NormalizePath(path);
    const auto it = by_lowercase_name_.find(absl::AsciiStrToLower(normalized));
    return it == by_lowercase_name_.end() ? std::string() : it->second;
  }

  std::shared_ptr<const ZipArchive> archive_;
  std::unordered_map<std::string, std::string> by_lowercase_name_;
};

class DiskFileReader : public FileReader {
 public:
  bool Exists(const std::string& path) const override {
    std::error_code error;
    return std::filesystem::is_regular_file(NormalizePath(path), error);
  }
  absl::StatusOr<std::string> Read(const std::string& path) const override {
    return ReadDiskFile(NormalizePath(path));
  }
  std::string Describe(const std::string& path) const override { return path; }
};

/// An Assimp stream over bytes held in memory.
class StringIOStream : public Assimp::IOStream {
 public:
  explicit StringIOStream(std::string bytes) : bytes_(std::move(bytes)) {}
  size_t Read(void* buffer, size_t size, size_t count) override {
    if (size == 0) return 0;
    const size_t available = (bytes_.size() - position_) / size;
    const size_t n = std::min(count, available);
    std::memcpy(buffer, bytes_.data() + position_, n * size);
    position_ += n * size;
    return n;
  }
  size_t Write(const void*, size_t, size_t) override { return 0; }
  aiReturn Seek(size_t offset, aiOrigin origin) override {
    size_t target = offset;
    if (origin == aiOrigin_CUR) target = position_ + offset;
    if (origin == aiOrigin_END) target = bytes_.size() - offset;
    if (target > bytes_.size()) return aiReturn_FAILURE;
    position_ = target;
    return aiReturn_SUCCESS;
  }
  size_t Tell() const override { return position_; }
  size_t FileSize() const override { return bytes_.size(); }
  void Flush() override {}

 private:
  std::string bytes_;
  size_t position_ = 0;
};

/// Lets Assimp open the MTL next to an OBJ through a FileReader (e.g. inside a zip archive).
class ReaderIOSystem : public Assimp::IOSystem {
 public:
  explicit ReaderIOSystem(const FileReader* reader) : reader_(reader) {}
  bool Exists(const char* path) const override { return reader_->Exists(path); }
  char getOsSeparator() const override { return '/'; }
  Assimp::IOStream* Open(const char* path, const char* mode) override {
    if (mode != nullptr && std::strchr(mode, 'w') != nullptr) return nullptr;
    absl::StatusOr<std::string> bytes = reader_->Read(path);
    if (!bytes.ok()) return nullptr;
    return new StringIOStream(*std::move(bytes));
  }
  void Close(Assimp::IOStream* stream) override { delete stream; }

 private:
  const FileReader* reader_;
};

// ---------------------------------------------------------------------------------------------
// Textures.

/// Decodes an uncompressed or run-length encoded true-colour TGA (OpenCV has no TGA codec) to BGR.
absl::StatusOr<cv::Mat> DecodeTga(const std::string& bytes) {
  const auto* data = reinterpret_cast<const unsigned char*>(bytes.data());
  if (bytes.size() < 18) return absl::DataLossError("TGA header truncated");
  const int id_length = data[0];
  const int color_map_type = data[1];
  const int image_type = data[2];
  const int width = data[12] | (data[13] << 8);
  const int height = data[14] | (data[15] << 8);
  const int bits = data[16];
  const bool top_down = (data[17] & 0x20) != 0;
  if (color_map_type != 0 || (image_type != 2 && image_type != 10) || (bits != 24 && bits != 32) ||
      width <= 0 || height <= 0) {
    return absl::UnimplementedError(absl::StrCat("unsupported TGA (type ", image_type, ", ", bits,
                                                 " bits); only true-colour 24/32 bit"));
  }
  const int channels = bits / 8;
  const size_t pixel_count = static_cast<size_t>(width) * static_cast<size_t>(height);
  std::vector<unsigned char> pixels(pixel_count * 3);
  size_t in = 18 + static_cast<size_t>(id_length);
  size_t out = 0;
  auto read_pixel = [&](size_t at) {
    pixels[out * 3 + 0] = data[at + 0];
    pixels[out * 3 + 1] = data[at + 1];
    pixels[out * 3 + 2] = data[at + 2];
    ++out;
  };
  while (out < pixel_count) {
    if (image_type == 2) {
      if (in + static_cast<size_t>(channels) > bytes.size()) break;
      read_pixel(in);
      in += static_cast<size_t>(channels);
      continue;
    }
    if (in >= bytes.size()) break;
    const int header = data[in++];
    const size_t run = static_cast<size_t>((header & 0x7F) + 1);
    if ((header & 0x80) != 0) {
      if (in + static_cast<size_t>(channels) > bytes.size()) break;
      for (size_t k = 0; k < run && out < pixel_count; ++k) read_pixel(in);
      in += static_cast<size_t>(channels);
    } else {
      for (size_t k = 0; k < run && out < pixel_count; ++k) {
        if (in + static_cast<size_t>(channels) > bytes.size()) break;
        read_pixel(in);
        in += static_cast<size_t>(channels);
      }
    }
  }
  if (out != pixel_count) return absl::DataLossError("TGA pixel data truncated");
  cv::Mat bgr = cv::Mat(height, width, CV_8UC3, pixels.data()).clone();
  if (!top_down) cv::flip(bgr, bgr, 0);
  return bgr;
}

/// Decodes an image file's bytes to CV_8UC3 RGB.
absl::StatusOr<cv::Mat> DecodeTexture(const std::string& bytes, const std::string& path) {
  cv::Mat bgr;
  if (absl::EndsWithIgnoreCase(path, ".tga")) {
    absl::StatusOr<cv::Mat> decoded = DecodeTga(bytes);
    if (!decoded.ok()) return decoded.status();
    bgr = *std::move(decoded);
  } else {
    try {
      bgr = cv::imdecode(
          cv::Mat(1, static_cast<int>(bytes.size()), CV_8UC1, const_cast<char*>(bytes.data())),
          cv::IMREAD_COLOR);
    } catch (const cv::Exception& e) {
      return absl::DataLossError(absl::StrCat("OpenCV cannot decode image: ", e.what()));
    }
  }
  if (bgr.empty() || bgr.type() != CV_8UC3) {
    return absl::DataLossError("not a decodable image");
  }
  cv::Mat rgb;
  cv::cvtColor(bgr, rgb, cv::COLOR_BGR2RGB);
  return rgb;
}

/// A deterministic colour from a small palette of saturated and muted tones.
Eigen::Vector3f PaletteColor(uint32_t index) {
  static const std::array<std::array<float, 3>, 12> kPalette = {{
      {0.85f, 0.15f, 0.15f},
      {0.10f, 0.45f, 0.85f},
      {0.95f, 0.80f, 0.10f},
      {0.15f, 0.65f, 0.25f},
      {0.95f, 0.50f, 0.10f},
      {0.55f, 0.20f, 0.70f},
      {0.95f, 0.95f, 0.92f},
      {0.10f, 0.10f, 0.12f},
      {0.45f, 0.80f, 0.85f},
      {0.90f, 0.45f, 0.65f},
      {0.50f, 0.35f, 0.20f},
      {0.60f, 0.60f, 0.62f},
  }};
  const auto& c = kPalette[index % kPalette.size()];
  return Eigen::Vector3f(c[0], c[1], c[2]);
}

/// A procedural pattern as float RGB in [0, 1] (size x size), seeded deterministically.
std::vector<Eigen::Vector3f> MakePattern(Pattern pattern, int size, uint32_t seed) {
  std::mt19937 random(seed);  // only raw engine output is used: identical on every platform
  auto uniform = [&random]() { return static_cast<float>(random() >> 8) / 16777216.0f; };
  const uint32_t first_color = random();
  std::vector<Eigen::Vector3f> colors;
  for (uint32_t k = 0; k < 4; ++k) colors.push_back(PaletteColor(first_color + k * 5));
  std::vector<Eigen::Vector3f> image(static_cast<size_t>(size) * static_cast<size_t>(size));
  switch (pattern) {
    case Pattern::kChecker: {
      const int cells = 12;
      for (int v = 0; v < size; ++v) {
        for (int u = 0; u < size; ++u) {
          const int cu = u * cells / size, cv = v * cells / size;
          // Two colours in a checker, with a third marking every fourth cell: less repetitive.
          const int index =
              ((cu + cv) % 2) + (((cu / 2 + cv / 2) % 2 == 0 && (cu + cv) % 2) ? 1 : 0);
          image[static_cast<size_t>(v * size + u)] = colors[static_cast<size_t>(index)];
        }
      }
      break;
    }
    case Pattern::kStripes: {
      // Diagonal stripes of random widths in the four colours.
      std::vector<float> edges;
      std::vector<int> stripe_colors;
      float at = 0.0f;
      while (at < 2.0f) {
        at += 0.03f + 0.07f * uniform();
        edges.push_back(at);
        stripe_colors.push_back(static_cast<int>(random() % 4));
      }
      for (int v = 0; v < size; ++v) {
        for (int u = 0; u < size; ++u) {
          const float t = static_cast<float>(u + v) / static_cast<float>(size);
          const size_t k =
              static_cast<size_t>(std::lower_bound(edges.begin(), edges.end(), t) - edges.begin());
          image[static_cast<size_t>(v * size + u)] =
              colors[static_cast<size_t>(stripe_colors[std::min(k, edges.size() - 1)])];
        }
      }
      break;
    }
    case Pattern::kNoise: {
      // Value noise (three octaves of bilinearly interpolated random grids) through a colour ramp.
      std::vector<float> value(image.size(), 0.0f);
      float amplitude = 1.0f, total = 0.0f;
      for (int grid : {4, 9, 19}) {
        std::vector<float> lattice(static_cast<size_t>((grid + 1) * (grid + 1)));
        for (float& x : lattice) x = uniform();
        for (int v = 0; v < size; ++v) {
          for (int u = 0; u < size; ++u) {
            const float x = static_cast<float>(u) * grid / size;
            const float y = static_cast<float>(v) * grid / size;
            const int x0 = static_cast<int>(x), y0 = static_cast<int>(y);
            const float fx = x - x0, fy = y - y0;
            auto at = [&](int i, int j) {
              return lattice[static_cast<size_t>(j * (grid + 1) + i)];
            };
            const float top = at(x0, y0) * (1 - fx) + at(x0 + 1, y0) * fx;
            const float bottom = at(x0, y0 + 1) * (1 - fx) + at(x0 + 1, y0 + 1) * fx;
            value[static_cast<size_t>(v * size + u)] += amplitude * (top * (1 - fy) + bottom * fy);
          }
        }
        total += amplitude;
        amplitude *= 0.5f;
      }
      for (size_t i = 0; i < image.size(); ++i) {
        const float t = std::clamp(value[i] / total * 1.6f - 0.3f, 0.0f, 0.999f) * 3.0f;
        const int k = static_cast<int>(t);
        const float f = t - k;
        image[i] =
            colors[static_cast<size_t>(k)] * (1 - f) + colors[static_cast<size_t>(k + 1)] * f;
      }
      break;
    }
    case Pattern::kNone:
      break;
  }
  return image;
}

// ---------------------------------------------------------------------------------------------
// Mesh conversion.

/// Where a model's files are and how to place it in its object frame.
struct ModelPlacement {
  /// Applied first, to the y-up model.
  Eigen::Matrix3f rotation = Eigen::Matrix3f::Identity();
  /// Sweet Home 3D: bounding box size (x, y, z) of the y-up model after scaling, in metres.
  bool has_box_size = false;
  Eigen::Vector3f box_size_m = Eigen::Vector3f::Zero();
  /// Otherwise: uniform scale, or the largest extent if > 0.
  float uniform_scale = 1.0f;
  float largest_extent_m = 0.0f;
};

absl::StatusOr<TriangleMesh> ConvertScene(const aiScene& scene, const FileReader& reader,
                                          const std::string& model_path,
                                          const std::string& texture_override,
                                          const std::string& object_name) {
  TriangleMesh mesh;
  std::map<std::string, std::shared_ptr<const cv::Mat>> textures;  // by resolved path
  auto load_texture =
      [&](const std::string& path) -> absl::StatusOr<std::shared_ptr<const cv::Mat>> {
    if (auto it = textures.find(path); it != textures.end()) return it->second;
    DON_ASSIGN_OR_RETURN(std::string bytes, reader.Read(path));
    absl::StatusOr<cv::Mat> image = DecodeTexture(bytes, path);
    if (!image.ok()) {
      return absl::Status(image.status().code(),
                          absl::StrCat("texture '", reader.Describe(path), "' of object '",
                                       object_name, "': ", image.status().message()));
    }
    auto texture = std::make_shared<const cv::Mat>(*std::move(image));
    textures.emplace(path, texture);
    return texture;
  };

  std::map<unsigned int, int> material_index;  // Assimp material -> ours
  auto convert_material = [&](unsigned int index) -> absl::StatusOr<int> {
    if (auto it = material_index.find(index); it != material_index.end()) return it->second;
    Material material;
    if (index < scene.mNumMaterials) {
      const aiMaterial& source = *scene.mMaterials[index];
      aiString name;
      if (source.Get(AI_MATKEY_NAME, name) == AI_SUCCESS) material.name = name.C_Str();
      aiColor3D diffuse;
      if (source.Get(AI_MATKEY_COLOR_DIFFUSE, diffuse) == AI_SUCCESS) {
        material.diffuse_rgb =
            Eigen::Vector3f(diffuse.r, diffuse.g, diffuse.b).cwiseMax(0.0f).cwiseMin(1.0f);
      }
      aiString texture_path;
      if (texture_override.empty() &&
          source.GetTexture(aiTextureType_DIFFUSE, 0, &texture_path) == AI_SUCCESS &&
          texture_path.length > 0) {
        const std::string path = texture_path.C_Str();
        if (path[0] == '*') {
          // Embedded texture (e.g. binary glTF): compressed bytes or raw BGRA texels.
          const aiTexture* embedded = scene.GetEmbeddedTexture(path.c_str());
          if (embedded != nullptr && embedded->mHeight == 0) {
            const std::string bytes(reinterpret_cast<const char*>(embedded->pcData),
                                    embedded->mWidth);
            absl::StatusOr<cv::Mat> image =
                DecodeTexture(bytes, absl::StrCat("embedded.", embedded->achFormatHint));
            if (!image.ok()) {
              return absl::DataLossError(absl::StrCat("embedded texture ", path, " of '",
                                                      reader.Describe(model_path),
                                                      "': ", image.status().message()));
            }
            material.texture = std::make_shared<const cv::Mat>(*std::move(image));
          } else if (embedded != nullptr) {
            cv::Mat bgra(static_cast<int>(embedded->mHeight), static_cast<int>(embedded->mWidth),
                         CV_8UC4, const_cast<aiTexel*>(embedded->pcData));
            cv::Mat rgb;
            cv::cvtColor(bgra, rgb, cv::COLOR_BGRA2RGB);
            material.texture = std::make_shared<const cv::Mat>(std::move(rgb));
          }
        } else {
          DON_ASSIGN_OR_RETURN(material.texture,
                               load_texture(JoinPath(DirectoryOf(model_path), path)));
        }
      }
    }
    if (!texture_override.empty()) {
      DON_ASSIGN_OR_RETURN(material.texture, load_texture(texture_override));
    }
    // A texture gives the albedo: OBJ's map_Kd multiplies Kd, which exporters often leave at an
    // arbitrary grey (0.8, or 0 with some), so textured materials are made white here.
    if (material.texture) material.diffuse_rgb = Eigen::Vector3f::Ones();
    mesh.materials.push_back(std::move(material));
    const int ours = static_cast<int>(mesh.materials.size()) - 1;
    material_index.emplace(index, ours);
    return ours;
  };

  bool any_uvs = false;
  for (unsigned int m = 0; m < scene.mNumMeshes; ++m) {
    any_uvs = any_uvs || scene.mMeshes[m]->HasTextureCoords(0);
  }
  for (unsigned int m = 0; m < scene.mNumMeshes; ++m) {
    const aiMesh& source = *scene.mMeshes[m];
    if ((source.mPrimitiveTypes & aiPrimitiveType_TRIANGLE) == 0) continue;
    DON_ASSIGN_OR_RETURN(const int material, convert_material(source.mMaterialIndex));
    const int base = static_cast<int>(mesh.vertices.size());
    for (unsigned int v = 0; v < source.mNumVertices; ++v) {
      const aiVector3D& p = source.mVertices[v];
      mesh.vertices.emplace_back(p.x, p.y, p.z);
      if (any_uvs) {
        if (source.HasTextureCoords(0)) {
          const aiVector3D& t = source.mTextureCoords[0][v];
          mesh.uvs.emplace_back(t.x, t.y);
        } else {
          mesh.uvs.emplace_back(0.0f, 0.0f);
        }
      }
    }
    for (unsigned int f = 0; f < source.mNumFaces; ++f) {
      const aiFace& face = source.mFaces[f];
      if (face.mNumIndices != 3) continue;
      mesh.triangles.emplace_back(base + static_cast<int>(face.mIndices[0]),
                                  base + static_cast<int>(face.mIndices[1]),
                                  base + static_cast<int>(face.mIndices[2]));
      mesh.triangle_materials.push_back(material);
    }
  }
  if (mesh.triangles.empty()) {
    return absl::DataLossError(absl::StrCat("model '", reader.Describe(model_path), "' of object '",
                                            object_name, "' has no triangles"));
  }
  // A texture on a model without any uvs (some catalog models) gets box-projected uvs later.
  return mesh;
}

/// Rotates, scales and converts y up to z up, then puts the bottom centre at the origin.
void PlaceInObjectFrame(const ModelPlacement& placement, TriangleMesh* mesh) {
  Eigen::AlignedBox3f box;
  for (Eigen::Vector3f& p : mesh->vertices) {
    p = placement.rotation * p;
    box.extend(p);
  }
  const Eigen::Vector3f extent = box.sizes();
  Eigen::Vector3f scale = Eigen::Vector3f::Constant(placement.uniform_scale);
  if (placement.has_box_size) {
    for (int i = 0; i < 3; ++i) {
      scale[i] = extent[i] > 1e-9f ? placement.box_size_m[i] / extent[i] : 1.0f;
    }
  } else if (placement.largest_extent_m > 0.0f && extent.maxCoeff() > 1e-9f) {
    scale.setConstant(placement.largest_extent_m / extent.maxCoeff());
  }
  // y up (x right, y up, z toward the viewer) to z up: (x, y, z)_O = (x, -z, y), a rotation.
  Eigen::Matrix3f z_up_from_y_up;
  z_up_from_y_up << 1, 0, 0, 0, 0, -1, 0, 1, 0;
  const Eigen::Matrix3f linear = z_up_from_y_up * scale.asDiagonal();
  Eigen::AlignedBox3f placed;
  for (Eigen::Vector3f& p : mesh->vertices) {
    p = linear * p;
    placed.extend(p);
  }
  const Eigen::Vector3f center = placed.center();
  const Eigen::Vector3f bottom_center(center.x(), center.y(), placed.min().z());
  for (Eigen::Vector3f& p : mesh->vertices) p -= bottom_center;
}

/// Keeps the connected parts (triangles joined by shared vertices) whose vertex centroid lies at
/// x > 0, drops the unused vertices (and their uvs), and moves the box's bottom centre back to
/// the origin. Used to take one shoe out of a pair placed side by side along x.
void KeepPlusXParts(TriangleMesh* mesh) {
  const int n = static_cast<int>(mesh->vertices.size());
  std::vector<int> parent(n);
  for (int i = 0; i < n; ++i) parent[i] = i;
  auto find = [&](int i) {
    while (parent[i] != i) i = parent[i] = parent[parent[i]];
    return i;
  };
  for (const Eigen::Vector3i& t : mesh->triangles) {
    for (int k = 1; k < 3; ++k) parent[find(t[k])] = find(t[0]);
  }
  std::vector<double> sum_x(n, 0.0);  // per part's root: its centroid's x times its size
  for (int i = 0; i < n; ++i) sum_x[find(i)] += mesh->vertices[i].x();
  std::vector<int> new_index(n, -1);
  TriangleMesh kept;
  kept.materials = mesh->materials;
  for (size_t t = 0; t < mesh->triangles.size(); ++t) {
    const Eigen::Vector3i& triangle = mesh->triangles[t];
    const int root = find(triangle[0]);
    if (sum_x[root] <= 0.0) continue;  // centroid at x <= 0
    Eigen::Vector3i remapped;
    for (int k = 0; k < 3; ++k) {
      int& index = new_index[triangle[k]];
      if (index < 0) {
        index = static_cast<int>(kept.vertices.size());
        kept.vertices.push_back(mesh->vertices[triangle[k]]);
        if (!mesh->uvs.empty()) kept.uvs.push_back(mesh->uvs[triangle[k]]);
      }
      remapped[k] = index;
    }
    kept.triangles.push_back(remapped);
    kept.triangle_materials.push_back(mesh->triangle_materials[t]);
  }
  const Eigen::AlignedBox3f box = kept.Bounds();
  if (!kept.vertices.empty()) {
    const Eigen::Vector3f bottom_center(box.center().x(), box.center().y(), box.min().z());
    for (Eigen::Vector3f& p : kept.vertices) p -= bottom_center;
  }
  *mesh = std::move(kept);
}

/// Simplifies a mesh by vertex clustering on the finest grid (cell sizes growing by 1.5x) that
/// reaches `max_triangles`. Each cluster keeps the first vertex's uv; triangles that collapse are
/// dropped. Clusters first also split by coarse uv (so texture seams stay apart); if that cannot
/// reach the limit, by position only.
void DecimateByClustering(int max_triangles, TriangleMesh* mesh) {
  const Eigen::AlignedBox3f box = mesh->Bounds();
  const float extent = std::max(box.sizes().maxCoeff(), 1e-9f);
  float cell = extent / 512.0f;
  bool split_by_uv = !mesh->uvs.empty();
  while (static_cast<int>(mesh->triangles.size()) > max_triangles) {
    if (cell > 2.0f * extent) {
      if (!split_by_uv) return;  // unreachable: one cell holds every vertex by now
      split_by_uv = false;
      cell = extent / 512.0f;
    }
    std::map<std::array<int64_t, 4>, int> cluster_of_cell;
    std::vector<int> cluster(mesh->vertices.size());
    TriangleMesh out;
    out.materials = mesh->materials;
    std::vector<int> members;
    for (size_t i = 0; i < mesh->vertices.size(); ++i) {
      const Eigen::Vector3f q = (mesh->vertices[i] - box.min()) / cell;
      // Vertices with far-apart uvs (texture seams) stay apart.
      const int64_t uv_key = !split_by_uv
                                 ? 0
                                 : static_cast<int64_t>(std::floor(mesh->uvs[i].x() * 8)) * 1024 +
                                       static_cast<int64_t>(std::floor(mesh->uvs[i].y() * 8));
      const std::array<int64_t, 4> key = {static_cast<int64_t>(q.x()), static_cast<int64_t>(q.y()),
                                          static_cast<int64_t>(q.z()), uv_key};
      auto [it, inserted] = cluster_of_cell.emplace(key, static_cast<int>(out.vertices.size()));
      if (inserted) {
        out.vertices.push_back(Eigen::Vector3f::Zero());
        members.push_back(0);
        if (!mesh->uvs.empty()) out.uvs.push_back(mesh->uvs[i]);
      }
      cluster[i] = it->second;
      out.vertices[static_cast<size_t>(it->second)] += mesh->vertices[i];
      ++members[static_cast<size_t>(it->second)];
    }
    for (size_t c = 0; c < out.vertices.size(); ++c) out.vertices[c] /= members[c];
    for (size_t t = 0; t < mesh->triangles.size(); ++t) {
      const Eigen::Vector3i& tri = mesh->triangles[t];
      const Eigen::Vector3i mapped(cluster[static_cast<size_t>(tri[0])],
                                   cluster[static_cast<size_t>(tri[1])],
                                   cluster[static_cast<size_t>(tri[2])]);
      if (mapped[0] == mapped[1] || mapped[1] == mapped[2] || mapped[0] == mapped[2]) continue;
      out.triangles.push_back(mapped);
      out.triangle_materials.push_back(mesh->triangle_materials[t]);
    }
    if (static_cast<int>(out.triangles.size()) <= max_triangles) {
      *mesh = std::move(out);
      return;
    }
    cell *= 1.5f;
  }
}

/// Replaces the uvs by a box projection.
///
/// Each triangle is projected along the axis of its normal's largest component onto the other two
/// axes; uv = (a - min_a, b - min_b) / largest extent, so uvs are in [0, 1] and a texture has the
/// same scale on every face. Vertices shared by triangles projected along different axes are
/// duplicated (same position), so the mesh gains vertices at those seams.
void BoxProjectUvs(TriangleMesh* mesh) {
  const Eigen::AlignedBox3f box = mesh->Bounds();
  const float extent = std::max(box.sizes().maxCoeff(), 1e-9f);
  std::map<std::pair<int, int>, int> split;  // (old vertex, axis) -> new vertex
  std::vector<Eigen::Vector3f> vertices;
  std::vector<Eigen::Vector2f> uvs;
  for (Eigen::Vector3i& tri : mesh->triangles) {
    const Eigen::Vector3f& a = mesh->vertices[static_cast<size_t>(tri[0])];
    const Eigen::Vector3f& b = mesh->vertices[static_cast<size_t>(tri[1])];
    const Eigen::Vector3f& c = mesh->vertices[static_cast<size_t>(tri[2])];
    int axis = 0;
    (b - a).cross(c - a).cwiseAbs().maxCoeff(&axis);
    const int u_axis = axis == 0 ? 1 : 0;
    const int v_axis = axis == 2 ? 1 : 2;
    for (int k = 0; k < 3; ++k) {
      auto [it, inserted] =
          split.emplace(std::make_pair(tri[k], axis), static_cast<int>(vertices.size()));
      if (inserted) {
        const Eigen::Vector3f& p = mesh->vertices[static_cast<size_t>(tri[k])];
        vertices.push_back(p);
        uvs.emplace_back((p[u_axis] - box.min()[u_axis]) / extent,
                         (p[v_axis] - box.min()[v_axis]) / extent);
      }
      tri[k] = it->second;
    }
  }
  mesh->vertices = std::move(vertices);
  mesh->uvs = std::move(uvs);
}

/// Replaces the appearance by a procedural texture on box-projected uvs. Each material's texture
/// is the pattern blended with the material's colour, which keeps e.g. soles and uppers apart.
void ApplyProceduralTexture(Pattern pattern, int size, uint32_t seed, TriangleMesh* mesh) {
  BoxProjectUvs(mesh);
  const std::vector<Eigen::Vector3f> image = MakePattern(pattern, size, seed);
  for (Material& material : mesh->materials) {
    cv::Mat texture(size, size, CV_8UC3);
    const Eigen::Vector3f tint =
        material.texture ? Eigen::Vector3f(0.7f, 0.7f, 0.7f) : material.diffuse_rgb;
    for (int v = 0; v < size; ++v) {
      for (int u = 0; u < size; ++u) {
        const Eigen::Vector3f color = 0.3f * tint + 0.7f * image[static_cast<size_t>(v * size + u)];
        texture.at<cv::Vec3b>(v, u) =
            cv::Vec3b(static_cast<uchar>(std::lround(255 * std::clamp(color.x(), 0.0f, 1.0f))),
                      static_cast<uchar>(std::lround(255 * std::clamp(color.y(), 0.0f, 1.0f))),
                      static_cast<uchar>(std::lround(255 * std::clamp(color.z(), 0.0f, 1.0f))));
      }
    }
    material.texture = std::make_shared<const cv::Mat>(std::move(texture));
    material.diffuse_rgb = Eigen::Vector3f::Ones();
  }
}

/// Whether an MTL text references an image texture (map_Kd) that `reader` has.
bool MtlHasImageTexture(const std::string& mtl, const std::string& directory,
                        const FileReader& reader) {
  for (absl::string_view line : absl::StrSplit(mtl, '\n')) {
    line = absl::StripAsciiWhitespace(line);
    if (!absl::StartsWithIgnoreCase(line, "map_Kd")) continue;
    // The file name is the last token (options such as -s may precede it).
    std::vector<absl::string_view> tokens = absl::StrSplit(line, ' ', absl::SkipWhitespace());
    if (tokens.size() < 2) continue;
    const std::string file(tokens.back());
    if (IsImageFile(file) && reader.Exists(JoinPath(directory, file))) return true;
  }
  return false;
}

}  // namespace

// ---------------------------------------------------------------------------------------------

struct ObjectLibrary::Entry {
  ObjectInfo info;
  Source source = Source::kSweetHome3d;
  std::shared_ptr<const ZipArchive> archive;  // Sweet Home 3D only
  std::string model_path;                     // zip entry name, or absolute file path
  std::string texture_override;               // absolute file path, or ""
  ModelPlacement placement;
  Pattern pattern = Pattern::kNone;
  bool single = false;
};

struct ObjectLibrary::Cache {
  std::mutex mutex;
  std::map<std::string, std::shared_ptr<const ObjectModel>> models;
};

absl::StatusOr<ObjectLibrary> ObjectLibrary::Create(const ObjectLibraryOptions& options) {
  if (options.max_triangles < 1 || options.procedural_texture_size < 8) {
    return absl::InvalidArgumentError(absl::StrCat("max_triangles (", options.max_triangles,
                                                   ") must be >= 1 and procedural_texture_size (",
                                                   options.procedural_texture_size, ") >= 8"));
  }
  auto entries = std::make_shared<std::map<std::string, Entry>>();
  struct Catalog {
    std::shared_ptr<const ZipArchive> archive;
    std::unique_ptr<ZipFileReader> reader;
    std::unordered_map<std::string, std::string> properties;
    std::unordered_map<std::string, std::string> index_of_id;  // "Scopia#cup" -> "112"
  };
  std::map<std::string, Catalog> catalogs;  // by file name; absent: folder missing
  std::error_code error;
  const bool has_sweethome3d = !options.sweethome3d_dir.empty() &&
                               std::filesystem::is_directory(options.sweethome3d_dir, error);
  const bool has_mujoco = !options.mujoco_samples_dir.empty() &&
                          std::filesystem::is_directory(options.mujoco_samples_dir, error);
  const bool has_assimp = !options.assimp_models_dir.empty() &&
                          std::filesystem::is_directory(options.assimp_models_dir, error);

  for (const CuratedObject& curated : kCuratedObjects) {
    Entry entry;
    entry.info.name = curated.name;
    entry.info.category = curated.category;
    entry.source = curated.source;
    entry.pattern = curated.pattern;
    entry.single = curated.single;
    std::string variant =
        curated.pattern == Pattern::kNone
            ? std::string()
            : absl::StrCat(" + procedural ", PatternName(curated.pattern), " texture");
    if (curated.single) absl::StrAppend(&variant, ", the +x shoe of the pair");
    if (curated.source == Source::kSweetHome3d) {
      if (!has_sweethome3d) continue;
      auto it = catalogs.find(curated.file);
      if (it == catalogs.end()) {
        const std::string path = absl::StrCat(options.sweethome3d_dir, "/", curated.file);
        Catalog catalog;
        DON_ASSIGN_OR_RETURN(std::unique_ptr<ZipArchive> archive, ZipArchive::Open(path));
        catalog.archive = std::move(archive);
        catalog.reader = std::make_unique<ZipFileReader>(catalog.archive);
        DON_ASSIGN_OR_RETURN(std::string text,
                             catalog.archive->Read("PluginFurnitureCatalog.properties"));
        catalog.properties = ParseProperties(text);
        for (const auto& [key, value] : catalog.properties) {
          if (absl::StartsWith(key, "id#")) catalog.index_of_id[value] = key.substr(3);
        }
        it = catalogs.emplace(curated.file, std::move(catalog)).first;
      }
      const Catalog& catalog = it->second;
      const auto index = catalog.index_of_id.find(curated.model);
      if (index == catalog.index_of_id.end()) {
        return absl::InternalError(absl::StrCat("curated object '", curated.name,
                                                "': no model with id '", curated.model,
                                                "' in catalog '", catalog.archive->path(), "'"));
      }
      auto property = [&](const std::string& key) -> std::string {
        const auto found = catalog.properties.find(absl::StrCat(key, "#", index->second));
        return found == catalog.properties.end() ? std::string() : found->second;
      };
      entry.archive = catalog.archive;
      // Catalog model paths are archive-absolute ("/scopia/cup/cup.obj"); entry names have no '/'.
      entry.model_path = NormalizePath(std::string(absl::StripPrefix(property("model"), "/")));
      float width = 0, depth = 0, height = 0;
      if (!absl::SimpleAtof(property("width"), &width) ||
          !absl::SimpleAtof(property("depth"), &depth) ||
          !absl::SimpleAtof(property("height"), &height) || width <= 0 || depth <= 0 ||
          height <= 0 || !catalog.reader->Exists(entry.model_path)) {
        return absl::InternalError(absl::StrCat(
            "curated object '", curated.name, "': catalog '", catalog.archive->path(), "' entry '",
            curated.model, "' has no usable model/width/depth/height (model '", entry.model_path,
            "', size '", property("width"), "' x '", property("depth"), "' x '", property("height"),
            "')"));
      }
      if (const std::string rotation = property("modelRotation"); !rotation.empty()) {
        absl::StatusOr<Eigen::Matrix3f> parsed = ParseRotation(rotation);
        if (!parsed.ok()) {
          return absl::InternalError(absl::StrCat("curated object '", curated.name,
                                                  "' in catalog '", catalog.archive->path(),
                                                  "': ", parsed.status().message()));
        }
        entry.placement.rotation = *parsed;
      }
      // Sweet Home 3D sizes the y-up model's box as width (x) x height (y) x depth (z).
      entry.placement.has_box_size = true;
      entry.placement.box_size_m =
          Eigen::Vector3f(width, height, depth) * static_cast<float>(0.01 * curated.scale);
      entry.info.source = absl::StrCat("sweethome3d-furniture:", curated.file, ":",
                                       entry.model_path, " (", curated.model, ")", variant);
      // Textured if one of the model folder's MTL files maps an image that the archive has.
      const std::string directory = DirectoryOf(entry.model_path);
      for (const std::string& name : catalog.archive->EntryNames()) {
        if (entry.info.textured) break;
        if (DirectoryOf(name) != directory || !absl::EndsWithIgnoreCase(name, ".mtl")) continue;
        DON_ASSIGN_OR_RETURN(std::string mtl, catalog.archive->Read(name));
        entry.info.textured = MtlHasImageTexture(mtl, directory, *catalog.reader);
      }
    } else {
      const bool mujoco = curated.source == Source::kMujoco;
      if (mujoco ? !has_mujoco : !has_assimp) continue;
      const std::string& dir = mujoco ? options.mujoco_samples_dir : options.assimp_models_dir;
      entry.model_path = NormalizePath(absl::StrCat(dir, "/", curated.file));
      if (!std::filesystem::is_regular_file(entry.model_path, error)) {
        return absl::InternalError(absl::StrCat("curated object '", curated.name, "': model '",
                                                entry.model_path, "' does not exist"));
      }
      if (*curated.texture != '\0') {
        entry.texture_override = NormalizePath(absl::StrCat(dir, "/", curated.texture));
      }
      if (*curated.rotation != '\0') {
        DON_ASSIGN_OR_RETURN(entry.placement.rotation, ParseRotation(curated.rotation));
      }
      entry.placement.uniform_scale = static_cast<float>(curated.scale);
      entry.placement.largest_extent_m = static_cast<float>(curated.largest_extent_m);
      entry.info.source = absl::StrCat(
          mujoco ? "libmujoco-samples:" : "assimp-testmodels:", entry.model_path, variant);
      // These models were chosen for their image textures; Load() verifies it.
      entry.info.textured = true;
    }
    if (curated.pattern != Pattern::kNone) entry.info.textured = true;
    DON_CHECK(entries->count(entry.info.name) == 0);
    entries->emplace(entry.info.name, std::move(entry));
  }
  ObjectLibrary library;
  library.options_ = options;
  library.entries_ = std::move(entries);
  library.cache_ = std::make_shared<Cache>();
  return library;
}

std::vector<ObjectInfo> ObjectLibrary::List() const {
  std::vector<ObjectInfo> infos;
  for (const auto& [name, entry] : *entries_) infos.push_back(entry.info);
  return infos;
}

std::vector<ObjectInfo> ObjectLibrary::ListCategory(const std::string& category) const {
  std::vector<ObjectInfo> infos;
  for (const auto& [name, entry] : *entries_) {
    if (entry.info.category == category) infos.push_back(entry.info);
  }
  return infos;
}

absl::StatusOr<std::shared_ptr<const ObjectModel>> ObjectLibrary::Load(
    const std::string& name) const {
  const auto found = entries_->find(name);
  if (found == entries_->end()) {
    std::vector<std::pair<size_t, std::string>> nearest;
    for (const auto& [candidate, entry] : *entries_) {
      nearest.emplace_back(EditDistance(name, candidate), candidate);
    }
    std::sort(nearest.begin(), nearest.end());
    std::vector<std::string> suggestions;
    for (size_t i = 0; i < nearest.size() && i < 5; ++i) suggestions.push_back(nearest[i].second);
    return absl::NotFoundError(
        absl::StrCat("no object '", name, "' in the object library (", entries_->size(),
                     " objects); nearest names: ", absl::StrJoin(suggestions, ", ")));
  }
  {
    std::lock_guard<std::mutex> lock(cache_->mutex);
    if (auto it = cache_->models.find(name); it != cache_->models.end()) return it->second;
  }
  const Entry& entry = found->second;

  // Models are loaded outside the lock; two threads racing on one name keep the first result.
  std::unique_ptr<FileReader> reader;
  if (entry.archive) {
    reader = std::make_unique<ZipFileReader>(entry.archive);
  } else {
    reader = std::make_unique<DiskFileReader>();
  }
  const std::string where =
      absl::StrCat("model '", reader->Describe(entry.model_path), "' of object '", name, "'");
  Assimp::Importer importer;
  importer.SetIOHandler(new ReaderIOSystem(reader.get()));  // the importer owns it
  importer.SetPropertyInteger(AI_CONFIG_PP_SBP_REMOVE,
                              aiPrimitiveType_POINT | aiPrimitiveType_LINE);
  importer.SetPropertyInteger(AI_CONFIG_PP_RVC_FLAGS,
                              aiComponent_NORMALS | aiComponent_TANGENTS_AND_BITANGENTS |
                                  aiComponent_COLORS | aiComponent_BONEWEIGHTS |
                                  aiComponent_ANIMATIONS | aiComponent_LIGHTS |
                                  aiComponent_CAMERAS);
  importer.SetPropertyBool(AI_CONFIG_PP_FD_REMOVE, true);
  const unsigned int flags = aiProcess_Triangulate | aiProcess_JoinIdenticalVertices |
                             aiProcess_PreTransformVertices | aiProcess_RemoveComponent |
                             aiProcess_SortByPType | aiProcess_FindDegenerates;
  const aiScene* scene = nullptr;
  try {
    scene = importer.ReadFile(entry.model_path, flags);
  } catch (const std::exception& e) {
    return absl::InternalError(absl::StrCat("Assimp threw reading ", where, ": ", e.what()));
  }
  if (scene == nullptr || scene->mRootNode == nullptr) {
    return absl::DataLossError(
        absl::StrCat("Assimp cannot read ", where, ": ", importer.GetErrorString()));
  }

  auto model = std::make_shared<ObjectModel>();
  model->name = name;
  model->category = entry.info.category;
  model->source = entry.info.source;
  DON_ASSIGN_OR_RETURN(
      model->mesh, ConvertScene(*scene, *reader, entry.model_path, entry.texture_override, name));
  importer.FreeScene();
  // Simplify first, so that placement makes the final mesh's box exact.
  if (static_cast<int>(model->mesh.triangles.size()) > options_.max_triangles) {
    DecimateByClustering(options_.max_triangles, &model->mesh);
  }
  PlaceInObjectFrame(entry.placement, &model->mesh);
  if (entry.single) {
    KeepPlusXParts(&model->mesh);
    if (model->mesh.triangles.empty()) {
      return absl::DataLossError(absl::StrCat(where, " has no part at x > 0 to keep"));
    }
  }
  if (!model->mesh.HasTexture()) {
    model->mesh.uvs.clear();  // uvs of a colour-only model mean nothing
  } else if (model->mesh.uvs.empty()) {
    BoxProjectUvs(&model->mesh);
  }
  if (entry.pattern != Pattern::kNone) {
    ApplyProceduralTexture(entry.pattern, options_.procedural_texture_size, StableHash(name),
                           &model->mesh);
  }
  if (entry.info.textured && !model->mesh.HasTexture()) {
    return absl::DataLossError(
        absl::StrCat(where, " was expected to have an image texture but has none"));
  }

  std::lock_guard<std::mutex> lock(cache_->mutex);
  auto [it, inserted] = cache_->models.emplace(name, std::move(model));
  return it->second;
}

}  // namespace don::sim
