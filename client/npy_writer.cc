#include "client/npy_writer.h"

#include <fstream>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"

namespace don::client {

std::string NpyHeader(const std::string& descr, const std::vector<int64_t>& shape) {
  std::string dims = absl::StrJoin(shape, ", ");
  if (shape.size() == 1) dims += ",";  // a one-element Python tuple
  std::string dict =
      absl::StrCat("{'descr': '", descr, "', 'fortran_order': False, 'shape': (", dims, "), }");
  // magic (6) + version (2) + header length (2) + dict + padding + '\n' = multiple of 64.
  const size_t unpadded = 10 + dict.size() + 1;
  dict.append((64 - unpadded % 64) % 64, ' ');
  dict.push_back('\n');
  std::string header("\x93NUMPY\x01\x00", 8);
  header.push_back(static_cast<char>(dict.size() & 0xff));
  header.push_back(static_cast<char>((dict.size() >> 8) & 0xff));
  return header + dict;
}

absl::Status WriteNpyFloat32(const std::filesystem::path& path, const std::string& data,
                             const std::vector<int64_t>& shape) {
  int64_t count = 1;
  for (int64_t dim : shape) count *= dim;
  if (static_cast<int64_t>(data.size()) != count * 4) {
    return absl::InvalidArgumentError(absl::StrCat("array of shape (", absl::StrJoin(shape, ", "),
                                                   ") needs ", count * 4, " bytes, got ",
                                                   data.size()));
  }
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  const std::string header = NpyHeader("<f4", shape);
  out.write(header.data(), static_cast<std::streamsize>(header.size()));
  out.write(data.data(), static_cast<std::streamsize>(data.size()));
  out.close();
  if (!out) return absl::InternalError(absl::StrCat("cannot write ", path.string()));
  return absl::OkStatus();
}

}  // namespace don::client
