#pragma once
// What the launcher (launcher.cpp) and the compose stacks (compose.cpp) hand to a process they
// start: this process's environment with some variables replaced, and argv/envp arrays.
#include <cstring>
#include <string>
#include <vector>

extern char** environ;

namespace nanomrac::stack {

/// This process's environment, `extra` ("NAME=VALUE") replacing what it has under the same
/// names (a shell that sourced a lab's env has NANOMRAC_DDS_SECURITY=...:shell: a child's
/// getenv would see the first).
inline std::vector<std::string> environment_with(const std::vector<std::string>& extra) {
  std::vector<std::string> env;
  for (char** e = environ; *e; ++e) {
    bool replaced = false;
    for (const auto& x : extra) replaced |= std::strncmp(*e, x.c_str(), x.find('=') + 1) == 0;
    if (!replaced) env.emplace_back(*e);
  }
  env.insert(env.end(), extra.begin(), extra.end());
  return env;
}

/// A null-terminated array of pointers into `v` (argv, envp for exec and posix_spawn); `v`
/// must outlive it.
inline std::vector<char*> c_strings(std::vector<std::string>& v) {
  std::vector<char*> out;
  for (auto& x : v) out.push_back(x.data());
  out.push_back(nullptr);
  return out;
}

}  // namespace nanomrac::stack
