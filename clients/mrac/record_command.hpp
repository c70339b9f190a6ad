#pragma once
// Reading recordings of mrac-recorder (MCAP, docs/recording.md):
//   mrac record info FILE [--json]                    channels, counts, times, compression
//   mrac record export FILE --topic T [--csv|--json] [-o OUT]   CDR decoded with the IDL's types
//   mrac record recover FILE [-o OUT]                 a truncated file rewritten with a summary
//   mrac report FILE [--plot PREFIX] [--json]         Fig. 10 / 11 and the tracking table of a run
//   mrac replay FILE [estimator flags of mrac sim]    the recorded r, u, y fed to another estimator
// Exit codes: 0 ok, 2 bad input (the message names it), 3 replay differs where it must not
// (--expect-identical), 1 other failures.
#include <iosfwd>
#include <string>

#include <CLI/CLI.hpp>

#include "estimator_flags.hpp"

namespace nanomrac::cli {

struct RecordCommand {
  CLI::App* sub = nullptr;
  CLI::App* info = nullptr;
  CLI::App* exp = nullptr;
  CLI::App* recover = nullptr;
  std::string file, topic, output, compression = "zstd";
  bool json = false, csv = false;
};
void add_record_command(CLI::App& app, RecordCommand& c);
int run_record(RecordCommand& c, std::ostream& out, std::ostream& err);

struct ReportCommand {
  CLI::App* sub = nullptr;
  std::string file, plot;
  std::string axis = "x";  // the stage's axis reported (x, or y of a raster, move or table run)
  unsigned long long run = 0;
  bool json = false;
};
void add_report_command(CLI::App& app, ReportCommand& c);
int run_report(ReportCommand& c, std::ostream& out, std::ostream& err);

struct ReplayCommand {
  CLI::App* sub = nullptr;
  std::string file, csv, plot;
  unsigned long long run = 0;
  int theta_delay = 400;
  EstimatorFlags est;
  bool json = false, expect_identical = false;
  double every_s = 0.5;
};
void add_replay_command(CLI::App& app, ReplayCommand& c);
int run_replay(ReplayCommand& c, std::ostream& out, std::ostream& err);

}  // namespace nanomrac::cli
