// The CLI that helps (issue 24): "did you mean" for commands and flags at every level, shell
// completion scripts that bash and zsh load and that complete the CLI's own words, and the
// progress of a long call: redrawn on a terminal, plain lines in a pipe.
#include <cstdio>
#include <fstream>
#include <string>
#include <unistd.h>

#include <gtest/gtest.h>

#include "cli_help.hpp"
#include "support/run_command.hpp"
#include "terminal.hpp"

namespace {
using Result = nanomrac::testing::CommandResult;
Result mrac(const std::string& args) { return nanomrac::testing::run_command(std::string(MRAC_BIN) + " " + args + " 2>&1"); }
Result shell(const std::string& script) { return nanomrac::testing::run_command(script + " 2>&1"); }
std::string read_all(std::FILE* f) {
  std::fflush(f);
  std::rewind(f);
  std::string s;
  char b[4096];
  for (std::size_t n; (n = std::fread(b, 1, sizeof b, f)) > 0;) s.append(b, n);
  return s;
}
}  // namespace

TEST(MracHelp, EditDistanceCountsASwapOnce) {
  EXPECT_EQ(nanomrac::cli::edit_distance("desing", "design"), 1);
  EXPECT_EQ(nanomrac::cli::edit_distance("sim", "sim"), 0);
  EXPECT_EQ(nanomrac::cli::edit_distance("", "abc"), 3);
  EXPECT_EQ(nanomrac::cli::nearest("desing", {"design", "sim", "ident"}), "design");
  EXPECT_EQ(nanomrac::cli::nearest("xyzzy", {"design", "sim", "ident"}), "");
}

TEST(MracHelp, ATypoGetsASuggestionAtEveryLevel) {
  struct Case {
    const char* args;
    const char* says;
  } cases[] = {
      {"desing", "'desing' is not a command of mrac; did you mean 'design'?"},
      {"sim --duratoin 3", "'--duratoin' is not a flag of mrac sim; did you mean '--duration'?"},
      {"lab run strt", "'strt' is not a command of mrac lab run; did you mean 'start'?"},
      {"lab rn", "'rn' is not a command of mrac lab; did you mean 'run'?"},
      {"lab run start --presset x", "did you mean '--preset'?"},
      {"ident --excitaton noise", "did you mean '--excitation'?"},
      {"xyzzy", "'xyzzy' is not a command of mrac (its commands: design, sim,"},
  };
  for (const auto& c : cases) {
    const Result r = mrac(c.args);
    EXPECT_EQ(r.code, 2) << c.args;
    EXPECT_NE(r.out.find(c.says), std::string::npos) << c.args << ": " << r.out;
  }
}

TEST(MracHelp, BashLoadsTheCompletionAndItCompletesEveryLevel) {
  const std::string script = testing::TempDir() + "mrac_completion_" + std::to_string(::getpid()) + ".bash";
  ASSERT_EQ(std::system((std::string(MRAC_BIN) + " completion bash > " + script).c_str()), 0);
  auto complete = [&](const std::string& words, int cword) {
    return shell("bash -c '. " + script + " && COMP_WORDS=(" + words + ") && COMP_CWORD=" + std::to_string(cword) +
                 " && _mrac && echo \"${COMPREPLY[*]}\" && complete -p mrac'");
  };
  Result r = complete("mrac ide", 1);
  EXPECT_EQ(r.code, 0) << r.out;
  EXPECT_NE(r.out.find("ident\n"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("complete -F _mrac mrac"), std::string::npos) << r.out;
  r = complete("mrac lab run st", 3);
  EXPECT_NE(r.out.find("start stop"), std::string::npos) << r.out;
  r = complete("mrac ident --exc", 2);
  EXPECT_NE(r.out.find("--excitation"), std::string::npos) << r.out;
  r = complete("mrac lab --json run ", 4);  // a flag between the commands
  EXPECT_NE(r.out.find("start"), std::string::npos) << r.out;
  EXPECT_EQ(mrac("completion fish").code, 2);
}

TEST(MracHelp, ZshLoadsTheCompletion) {
  if (std::system("command -v zsh >/dev/null 2>&1") != 0) GTEST_SKIP() << "no zsh (deploy/nanomrac.sh test installs it)";
  const std::string script = testing::TempDir() + "mrac_completion_" + std::to_string(::getpid()) + ".zsh";
  ASSERT_EQ(std::system((std::string(MRAC_BIN) + " completion zsh > " + script).c_str()), 0);
  // As zsh's completion system calls it (bashcompinit: 0-based words); zsh filters the words by
  // the prefix itself, so the function offers the level's words.
  const Result r = shell("zsh -fc 'autoload -U compinit && compinit -u -d /dev/null && . " + script +
                         " && setopt ksharrays && COMP_WORDS=(mrac lab run st) && COMP_CWORD=3 && _mrac && print -r -- \"${COMPREPLY[*]}\"'");
  EXPECT_EQ(r.code, 0) << r.out;
  EXPECT_NE(r.out.find("start stop wait show list"), std::string::npos) << r.out;
  EXPECT_EQ(r.out.find("design"), std::string::npos) << "the top level's words at lab run: " << r.out;
}

TEST(MracHelp, ProgressIsALineOnATerminalAndPlainLinesInAPipe) {
  std::FILE* tty = std::tmpfile();
  std::FILE* pipe = std::tmpfile();
  {
    nanomrac::cli::ProgressBar t("run", true, tty, 0.0), p("run", false, pipe, 0.0);
    for (int i = 0; i <= 100; ++i) {
      t.update(static_cast<std::size_t>(i), 100, "RMSE 3.1 nm");
      p.update(static_cast<std::size_t>(i), 100, "RMSE 3.1 nm");
    }
    p.waiting("no run is active");
  }
  const std::string a = read_all(tty), b = read_all(pipe);
  EXPECT_NE(a.find("\r\033[Krun [##"), std::string::npos) << a;
  EXPECT_NE(a.find("100 %"), std::string::npos);
  EXPECT_NE(a.find("left  RMSE 3.1 nm"), std::string::npos) << a;
  EXPECT_EQ(a.find('\n'), std::string::npos) << "one line redrawn";
  EXPECT_EQ(b.find('\r'), std::string::npos) << "no control characters in a pipe: " << b;
  EXPECT_EQ(b.find('\033'), std::string::npos);
  EXPECT_NE(b.find("run: 10 % after "), std::string::npos) << b;
  EXPECT_NE(b.find("run: 100 % after "), std::string::npos) << b;
  EXPECT_NE(b.find(" left; RMSE 3.1 nm\n"), std::string::npos) << b;
  EXPECT_NE(b.find("run: waiting: no run is active\n"), std::string::npos) << b;
  int lines = 0;
  for (char c : b) lines += c == '\n';
  EXPECT_EQ(lines, 11) << "a line per tenth and the wait: " << b;
  std::fclose(tty);
  std::fclose(pipe);
  // A quick call says nothing at all.
  std::FILE* quick = std::tmpfile();
  {
    nanomrac::cli::ProgressBar q("quick", false, quick);
    for (int i = 0; i <= 100; ++i) q.update(static_cast<std::size_t>(i), 100);
  }
  EXPECT_EQ(read_all(quick), "");
  std::fclose(quick);
}
