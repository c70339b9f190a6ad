#include "gnuplot.hpp"

#include <cstdio>
#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <stdexcept>
#include <unistd.h>

namespace nanomrac::cli {

std::string gnuplot_quote(const std::string& path) {
  std::string q = "'";
  for (char c : path) {
    if (c == '\'') q += "''";
    else q += c;
  }
  return q + "'";
}

TempFile::TempFile(const char* stem) {
  // In $TMPDIR when set (as mktemp(1) does), else /tmp.
  const char* env = std::getenv("TMPDIR");
  const std::string dir = env && *env ? env : "/tmp";
  std::string name = dir + "/" + stem + "-XXXXXX";
  const int fd = mkstemp(name.data());
  if (fd < 0) throw std::runtime_error("cannot create a temporary file in " + dir + ": " + std::strerror(errno));
  close(fd);
  path_ = name;
}

TempFile::~TempFile() { std::remove(path_.c_str()); }

void run_gnuplot(const std::string& script) {
  if (std::system("command -v gnuplot >/dev/null 2>&1") != 0)
    throw std::runtime_error("gnuplot not found on PATH (Debian package gnuplot-nox); needed for --plot");
  const TempFile file("mrac-plot");
  {
    std::ofstream f(file.path());
    f << script;
  }
  const std::string cmd = "gnuplot " + file.path() + " 2>&1";
  FILE* p = popen(cmd.c_str(), "r");
  std::string output;
  if (p) {
    char buf[512];
    while (std::fgets(buf, sizeof buf, p)) output += buf;
  }
  const int rc = p ? pclose(p) : -1;
  if (rc != 0) throw std::runtime_error("gnuplot failed: " + output);
}

}  // namespace nanomrac::cli
