#pragma once
// The stack folder's files, as the launcher (launcher.cpp) and the compose stacks
// (compose.cpp) read and write them: whole, and replaced at once (a reader polling a file
// never sees half of it).
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>

namespace nanomrac::stack {

/// The whole of `path` ("" when it cannot be read).
inline std::string read_all(const std::string& path) {
  std::ifstream f(path);
  std::stringstream ss;
  ss << f.rdbuf();
  return ss.str();
}

/// Writes `text` to `path` through a temporary file and a rename.
inline void write_file(const std::string& path, const std::string& text) {
  const std::string tmp = path + ".tmp";
  std::ofstream(tmp) << text;
  std::filesystem::rename(tmp, path);
}

}  // namespace nanomrac::stack
