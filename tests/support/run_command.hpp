#pragma once
// Runs a shell command and captures its output and exit code (CLI tests).
#include <cstdio>
#include <string>
#include <sys/wait.h>

namespace nanomrac::testing {

struct CommandResult {
  int code = -1;
  std::string out;
};

inline CommandResult run_command(const std::string& cmd) {
  CommandResult r;
  FILE* p = popen(cmd.c_str(), "r");
  if (!p) return r;
  char buf[4096];
  std::size_t n;
  while ((n = fread(buf, 1, sizeof buf, p)) > 0) r.out.append(buf, n);
  const int st = pclose(p);
  r.code = WIFEXITED(st) ? WEXITSTATUS(st) : -1;
  return r;
}

}  // namespace nanomrac::testing
