#pragma once
// What the CLI does for its user beyond parsing (issue 24), from the CLI's own definition (the
// CLI11 tree main.cpp builds), so that a new subcommand or flag needs nothing here:
//  - "did you mean": after a parse error, the words the deepest subcommand given did not take
//    are compared with its subcommands (a word) or its flags (a word starting with '-'), by the
//    optimal-string-alignment distance (a swap of two neighbours counts one: desing -> design);
//    the nearest within 2 edits (1 for words of up to 4 letters) is suggested;
//  - shell completion: `mrac completion bash|zsh` prints a script that completes subcommands at
//    every level and each one's flags (zsh through its bashcompinit: the same function).
#include <string>
#include <vector>

#include <CLI/CLI.hpp>

namespace nanomrac::cli {

/// The edit distance of a and b (insertions, deletions, substitutions, swaps of neighbours).
int edit_distance(const std::string& a, const std::string& b);

/// The nearest of `candidates` to `word` within the bound above, or "".
std::string nearest(const std::string& word, const std::vector<std::string>& candidates);

/// After a parse error of `root`: "'desing' is not a command of mrac; did you mean 'design'?"
/// (one line per word it can place), or "" when it has no suggestion.
std::string suggestions(const CLI::App& root);

/// The completion script for `shell` ("bash" or "zsh"); throws std::invalid_argument naming
/// the allowed shells.
std::string completion_script(const CLI::App& root, const std::string& shell);

}  // namespace nanomrac::cli
