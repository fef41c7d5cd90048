#include "core/scene/ply_io.h"

#include <cstring>
#include <fstream>
#include <sstream>
#include <string>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"

namespace don::scene {
namespace {

struct Property {
  std::string name;
  std::string type;        // scalar type, or the item type of a list
  std::string count_type;  // non-empty for a list
};

struct Element {
  std::string name;
  size_t count = 0;
  std::vector<Property> properties;
};

int TypeSize(const std::string& type) {
  if (type == "char" || type == "uchar" || type == "int8" || type == "uint8") return 1;
  if (type == "short" || type == "ushort" || type == "int16" || type == "uint16") return 2;
  if (type == "int" || type == "uint" || type == "float" || type == "int32" ||
      type == "uint32" || type == "float32")
    return 4;
  if (type == "double" || type == "float64") return 8;
  return 0;
}

double ReadBinaryScalar(const char* p, const std::string& type) {
  if (type == "char" || type == "int8") return *reinterpret_cast<const int8_t*>(p);
  if (type == "uchar" || type == "uint8") return *reinterpret_cast<const uint8_t*>(p);
  int16_t s16;
  uint16_t u16;
  int32_t s32;
  uint32_t u32;
  float f;
  double d;
  if (type == "short" || type == "int16") return (std::memcpy(&s16, p, 2), s16);
  if (type == "ushort" || type == "uint16") return (std::memcpy(&u16, p, 2), u16);
  if (type == "int" || type == "int32") return (std::memcpy(&s32, p, 4), s32);
  if (type == "uint" || type == "uint32") return (std::memcpy(&u32, p, 4), u32);
  if (type == "float" || type == "float32") return (std::memcpy(&f, p, 4), f);
  return (std::memcpy(&d, p, 8), d);
}

}  // namespace

absl::StatusOr<PlyData> ReadPly(const std::filesystem::path& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return absl::NotFoundError(absl::StrCat("cannot open ", path.string()));
  std::string line;
  std::getline(in, line);
  if (line.rfind("ply", 0) != 0) {
    return absl::InvalidArgumentError(absl::StrCat(path.string(), " is not a PLY file"));
  }
  std::string format;
  std::vector<Element> elements;
  while (std::getline(in, line)) {
    if (!line.empty() && line.back() == '\r') line.pop_back();
    std::vector<std::string> words = absl::StrSplit(line, ' ', absl::SkipEmpty());
    if (words.empty() || words[0] == "comment" || words[0] == "obj_info") continue;
    if (words[0] == "end_header") break;
    if (words[0] == "format" && words.size() >= 2) {
      format = words[1];
    } else if (words[0] == "element" && words.size() == 3) {
      elements.push_back({words[1], std::stoul(words[2]), {}});
    } else if (words[0] == "property" && !elements.empty()) {
      if (words.size() == 5 && words[1] == "list") {
        elements.back().properties.push_back({words[4], words[3], words[2]});
      } else if (words.size() == 3) {
        elements.back().properties.push_back({words[2], words[1], ""});
      }
    }
  }
  if (format != "binary_little_endian" && format != "ascii") {
    return absl::UnimplementedError(
        absl::StrCat(path.string(), ": PLY format '", format, "' is not supported"));
  }
  const bool binary = format == "binary_little_endian";
  PlyData data;
  for (const Element& element : elements) {
    // Read every row of this element as doubles; lists flatten into `list_values`.
    int x = -1, y = -1, z = -1, r = -1, g = -1, b = -1;
    for (int i = 0; i < static_cast<int>(element.properties.size()); ++i) {
      const std::string& n = element.properties[i].name;
      if (n == "x") x = i;
      if (n == "y") y = i;
      if (n == "z") z = i;
      if (n == "red") r = i;
      if (n == "green") g = i;
      if (n == "blue") b = i;
    }
    const bool is_vertex = element.name == "vertex";
    const bool is_face = element.name == "face";
    if (is_vertex && (x < 0 || y < 0 || z < 0)) {
      return absl::InvalidArgumentError(absl::StrCat(path.string(), ": vertex has no x/y/z"));
    }
    std::vector<double> scalars(element.properties.size());
    std::vector<int> list;
    char buffer[8];
    for (size_t row = 0; row < element.count; ++row) {
      for (size_t p = 0; p < element.properties.size(); ++p) {
        const Property& property = element.properties[p];
        if (!property.count_type.empty()) {
          double count_value;
          if (binary) {
            in.read(buffer, TypeSize(property.count_type));
            count_value = ReadBinaryScalar(buffer, property.count_type);
          } else {
            in >> count_value;
          }
          list.resize(static_cast<size_t>(count_value));
          for (int& item : list) {
            if (binary) {
              in.read(buffer, TypeSize(property.type));
              item = static_cast<int>(ReadBinaryScalar(buffer, property.type));
            } else {
              in >> item;
            }
          }
        } else if (binary) {
          const int size = TypeSize(property.type);
          if (size == 0) {
            return absl::InvalidArgumentError(
                absl::StrCat(path.string(), ": unknown PLY type ", property.type));
          }
          in.read(buffer, size);
          scalars[p] = ReadBinaryScalar(buffer, property.type);
        } else {
          in >> scalars[p];
        }
      }
      if (!in) {
        return absl::DataLossError(absl::StrCat(path.string(), ": truncated ", element.name,
                                                " data at row ", row));
      }
      if (is_vertex) {
        data.vertices.emplace_back(scalars[x], scalars[y], scalars[z]);
        if (r >= 0 && g >= 0 && b >= 0) {
          data.colours.push_back({static_cast<unsigned char>(scalars[r]),
                                  static_cast<unsigned char>(scalars[g]),
                                  static_cast<unsigned char>(scalars[b])});
        }
      } else if (is_face) {
        for (size_t k = 2; k < list.size(); ++k) data.triangles.emplace_back(list[0], list[k - 1], list[k]);
      }
    }
  }
  for (const auto& t : data.triangles) {
    for (int k = 0; k < 3; ++k) {
      if (t[k] < 0 || t[k] >= static_cast<int>(data.vertices.size())) {
        return absl::InvalidArgumentError(
            absl::StrCat(path.string(), ": face index ", t[k], " out of range"));
      }
    }
  }
  return data;
}

absl::Status WritePly(const PlyData& data, const std::filesystem::path& path) {
  const std::filesystem::path temp = path.string() + ".tmp";
  {
    std::ofstream out(temp, std::ios::binary | std::ios::trunc);
    if (!out) return absl::PermissionDeniedError(absl::StrCat("cannot write ", temp.string()));
    const bool has_colour = data.colours.size() == data.vertices.size() && !data.vertices.empty();
    out << "ply\nformat binary_little_endian 1.0\nelement vertex " << data.vertices.size()
        << "\nproperty float x\nproperty float y\nproperty float z\n";
    if (has_colour) out << "property uchar red\nproperty uchar green\nproperty uchar blue\n";
    if (!data.triangles.empty()) {
      out << "element face " << data.triangles.size()
          << "\nproperty list uchar int vertex_indices\n";
    }
    out << "end_header\n";
    for (size_t i = 0; i < data.vertices.size(); ++i) {
      out.write(reinterpret_cast<const char*>(data.vertices[i].data()), 12);
      if (has_colour) out.write(reinterpret_cast<const char*>(data.colours[i].data()), 3);
    }
    for (const auto& t : data.triangles) {
      const unsigned char three = 3;
      out.write(reinterpret_cast<const char*>(&three), 1);
      const int32_t indices[3] = {t[0], t[1], t[2]};
      out.write(reinterpret_cast<const char*>(indices), 12);
    }
    if (!out) return absl::DataLossError(absl::StrCat("failed writing ", temp.string()));
  }
  std::error_code error;
  std::filesystem::rename(temp, path, error);
  if (error) return absl::PermissionDeniedError(absl::StrCat("cannot rename to ", path.string()));
  return absl::OkStatus();
}

}  // namespace don::scene
