#include "cli_help.hpp"

#include <algorithm>
#include <map>
#include <sstream>
#include <stdexcept>

namespace nanomrac::cli {
namespace {

std::vector<const CLI::App*> children(const CLI::App& a) {
  std::vector<const CLI::App*> out;
  for (const CLI::App* s : a.get_subcommands([](const CLI::App*) { return true; }))
    if (!s->get_name().empty()) out.push_back(s);
  return out;
}

std::vector<std::string> flags_of(const CLI::App& a) {
  std::vector<std::string> out;
  for (const CLI::Option* o : a.get_options()) {
    for (const auto& l : o->get_lnames()) out.push_back("--" + l);
    for (const auto& s : o->get_snames()) out.push_back("-" + s);
  }
  return out;
}

/// The subcommands the command line named, the root first, and the path of names to the last.
std::vector<const CLI::App*> named(const CLI::App& root, std::string& path) {
  std::vector<const CLI::App*> chain{&root};
  path = root.get_name();
  for (bool down = true; down;) {
    down = false;
    for (const CLI::App* s : children(*chain.back()))
      if (s->parsed()) {
        chain.push_back(s);
        path += " " + s->get_name();
        down = true;
        break;
      }
  }
  return chain;
}

std::string quoted(const std::string& w) { return "'" + w + "'"; }

}  // namespace

int edit_distance(const std::string& a, const std::string& b) {
  const std::size_t n = a.size(), m = b.size();
  std::vector<std::vector<int>> d(n + 1, std::vector<int>(m + 1));
  for (std::size_t i = 0; i <= n; ++i) d[i][0] = static_cast<int>(i);
  for (std::size_t j = 0; j <= m; ++j) d[0][j] = static_cast<int>(j);
  for (std::size_t i = 1; i <= n; ++i)
    for (std::size_t j = 1; j <= m; ++j) {
      const int cost = a[i - 1] == b[j - 1] ? 0 : 1;
      d[i][j] = std::min({d[i - 1][j] + 1, d[i][j - 1] + 1, d[i - 1][j - 1] + cost});
      if (i > 1 && j > 1 && a[i - 1] == b[j - 2] && a[i - 2] == b[j - 1]) d[i][j] = std::min(d[i][j], d[i - 2][j - 2] + 1);
    }
  return d[n][m];
}

std::string nearest(const std::string& word, const std::vector<std::string>& candidates) {
  const std::string bare = word.substr(word.find_first_not_of('-') == std::string::npos ? 0 : word.find_first_not_of('-'));
  const int bound = bare.size() <= 4 ? 1 : 2;
  std::string best;
  int best_d = bound + 1;
  for (const auto& c : candidates) {
    const std::string cb = c.substr(c.find_first_not_of('-') == std::string::npos ? 0 : c.find_first_not_of('-'));
    int dist = edit_distance(bare, cb);
    // A prefix of a longer name ("--dur" for "--duration") is what the user meant too.
    if (bare.size() >= 3 && cb.compare(0, bare.size(), bare) == 0) dist = std::min(dist, 1);
    if (dist < best_d) best_d = dist, best = c;
  }
  return best;
}

std::string suggestions(const CLI::App& root) {
  std::string path;
  const auto chain = named(root, path);
  const CLI::App* a = chain.back();
  std::vector<std::string> subs;
  for (const CLI::App* s : children(*a)) subs.push_back(s->get_name());
  // The flags of the last subcommand and of those above it (a subcommand that falls through
  // takes its parents' flags too), and the words none of them took (kept where they stopped).
  std::vector<std::string> flags, words;
  for (auto it = chain.rbegin(); it != chain.rend(); ++it) {
    for (const auto& f : flags_of(**it)) flags.push_back(f);
    for (const auto& w : (*it)->remaining())
      if (std::find(words.begin(), words.end(), w) == words.end()) words.push_back(w);
  }
  std::ostringstream out;
  for (const auto& w : words) {
    if (w.empty()) continue;
    if (w[0] == '-') {
      const std::string flag = w.substr(0, w.find('='));
      const std::string n = nearest(flag, flags);
      if (!n.empty()) out << quoted(flag) << " is not a flag of " << path << "; did you mean " << quoted(n) << "?\n";
    } else if (!subs.empty()) {
      const std::string n = nearest(w, subs);
      if (!n.empty()) {
        out << quoted(w) << " is not a command of " << path << "; did you mean " << quoted(n) << "?\n";
      } else {
        std::string all;
        for (const auto& s : subs) all += (all.empty() ? "" : ", ") + s;
        out << quoted(w) << " is not a command of " << path << " (its commands: " << all << ")\n";
      }
      break;  // what follows an unknown command is its arguments
    }
  }
  return out.str();
}

std::string completion_script(const CLI::App& root, const std::string& shell) {
  if (shell != "bash" && shell != "zsh") throw std::invalid_argument("completion: '" + shell + "' is not a shell it knows (bash, zsh)");
  // Each command path ("mrac lab run": no empty key, which an associative array refuses) and the words completing after it: its subcommands and flags.
  std::map<std::string, std::string> words;
  const std::string name = root.get_name();
  std::vector<std::pair<std::string, const CLI::App*>> todo{{name, &root}};
  while (!todo.empty()) {
    auto [p, a] = todo.back();
    todo.pop_back();
    std::string w;
    for (const CLI::App* s : children(*a)) {
      w += (w.empty() ? "" : " ") + s->get_name();
      todo.push_back({p + " " + s->get_name(), s});
    }
    for (const auto& f : flags_of(*a)) w += (w.empty() ? "" : " ") + f;
    words[p] = w;
  }
  std::ostringstream s;
  s << "# " << name << " " << shell << " completion, generated by `" << name << " completion " << shell << "` from the CLI's own definition.\n";
  if (shell == "bash")
    s << "#   . <(" << name << " completion bash)      # or save it under /etc/bash_completion.d/" << name << "\n";
  else
    s << "#   . <(" << name << " completion zsh)       # in ~/.zshrc (after compinit); uses zsh's bashcompinit\n"
      << "autoload -U +X bashcompinit && bashcompinit\n";
  s << "declare -A _" << name << "_words=(\n";
  for (const auto& [p, w] : words) s << "  [\"" << p << "\"]=\"" << w << "\"\n";
  s << ")\n"
    << "_" << name << "() {\n"
    // (Keys through a variable: zsh takes quotes inside a subscript literally.)
    << "  local cur=\"${COMP_WORDS[COMP_CWORD]}\" path=" << name << " key w i\n"
    << "  for ((i = 1; i < COMP_CWORD; i++)); do\n"
    << "    w=\"${COMP_WORDS[i]}\"\n"
    << "    [[ $w == -* ]] && continue\n"
    << "    key=\"$path $w\"\n"
    << "    [[ -n \"${_" << name << "_words[$key]+x}\" ]] && path=\"$key\"\n"
    << "  done\n"
    << "  COMPREPLY=($(compgen -W \"${_" << name << "_words[$path]}\" -- \"$cur\"))\n"
    << "}\n"
    << "complete -F _" << name << " " << name << "\n";
  return s.str();
}

}  // namespace nanomrac::cli
