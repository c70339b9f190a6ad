// mrac — nanomrac's command-line tool: `mrac design --help`, `mrac sim --help`, `mrac ident --help`, `mrac ctl --help`, `mrac lab --help`, `mrac record --help`, `mrac report --help`, `mrac replay --help`, `mrac health --help`, `mrac stack --help`, `mrac config keys`.
#include <iostream>
#include <sstream>

#include <CLI/CLI.hpp>

#include "cli_help.hpp"
#include "config/cli_args.hpp"
#include "config_command.hpp"
#include "ctl_command.hpp"
#include "design_command.hpp"
#include "health_command.hpp"
#include "ident_command.hpp"
#include "lab_command.hpp"
#include "record_command.hpp"
#include "scan_command.hpp"
#include "sim_command.hpp"
#include "stack_command.hpp"

int main(int argc, char** argv) {
  CLI::App app{"mrac — adaptive control of a piezo nanopositioner (nanomrac)", "mrac"};
  app.require_subcommand(1);
  nanomrac::cli::DesignCommand design;
  nanomrac::cli::add_design_command(app, design);
  nanomrac::cli::SimCommand sim;
  nanomrac::cli::add_sim_command(app, sim);
  nanomrac::cli::IdentCommand ident;
  nanomrac::cli::add_ident_command(app, ident);
  nanomrac::cli::ScanCommand scan;
  nanomrac::cli::add_scan_command(app, scan);
  nanomrac::cli::MoveCommand move;
  nanomrac::cli::add_move_command(app, move);
  nanomrac::cli::WaveCommand wave;
  nanomrac::cli::add_wave_command(app, wave);
  nanomrac::cli::CtlCommand ctl;
  nanomrac::cli::add_ctl_command(app, ctl);
  nanomrac::cli::LabCommand lab;
  nanomrac::cli::add_lab_command(app, lab);
  nanomrac::cli::RecordCommand record;
  nanomrac::cli::add_record_command(app, record);
  nanomrac::cli::ReportCommand report;
  nanomrac::cli::add_report_command(app, report);
  nanomrac::cli::HealthCommand health;
  nanomrac::cli::add_health_command(app, health);
  nanomrac::cli::ReplayCommand replay;
  nanomrac::cli::add_replay_command(app, replay);
  nanomrac::cli::StackCommand stack;
  nanomrac::cli::add_stack_command(app, stack);
  nanomrac::cli::ConfigCommand config;
  nanomrac::cli::add_config_command(app, config);
  std::string shell;
  CLI::App* completion = app.add_subcommand("completion", "print a shell completion script (bash or zsh) made from these commands");
  completion->add_option("shell", shell, "bash | zsh")->required()->check(CLI::IsMember({"bash", "zsh"}));
  if (const std::string m = nanomrac::config::empty_value_message(argc, argv); !m.empty()) {
    std::cerr << "mrac: error: " << m << "\n";
    return 2;
  }
  try {
    app.parse(argc, argv);
  } catch (const CLI::CallForHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForAllHelp& e) {
    return app.exit(e);
  } catch (const CLI::ParseError& e) {
    // A word the CLI does not know, near one it does: said instead of CLI11's generic reason.
    if (const std::string hint = nanomrac::cli::suggestions(app); !hint.empty()) {
      std::istringstream lines(hint);
      for (std::string l; std::getline(lines, l);) std::cerr << "mrac: error: " << l << "\n";
      std::cerr << "Run with --help for more information.\n";
      return 2;
    }
    app.exit(e);  // prints the reason and usage
    return 2;
  }
  if (completion->parsed()) {
    std::cout << nanomrac::cli::completion_script(app, shell);
    return 0;
  }
  if (design.sub->parsed()) return nanomrac::cli::run_design(design, std::cout, std::cerr);
  if (sim.sub->parsed()) return nanomrac::cli::run_sim(sim, std::cout, std::cerr);
  if (ident.sub->parsed()) return nanomrac::cli::run_ident(ident, std::cout, std::cerr);
  if (scan.sub->parsed()) return nanomrac::cli::run_scan(scan, std::cout, std::cerr);
  if (move.sub->parsed()) return nanomrac::cli::run_move(move, std::cout, std::cerr);
  if (wave.sub->parsed()) return nanomrac::cli::run_wave(wave, std::cout, std::cerr);
  if (ctl.sub->parsed()) return nanomrac::cli::run_ctl(ctl, std::cout, std::cerr);
  if (lab.sub->parsed()) return nanomrac::cli::run_lab(lab, std::cout, std::cerr);
  if (record.sub->parsed()) return nanomrac::cli::run_record(record, std::cout, std::cerr);
  if (report.sub->parsed()) return nanomrac::cli::run_report(report, std::cout, std::cerr);
  if (health.sub->parsed()) return nanomrac::cli::run_health(health, std::cout, std::cerr);
  if (replay.sub->parsed()) return nanomrac::cli::run_replay(replay, std::cout, std::cerr);
  if (config.sub->parsed()) return nanomrac::cli::run_config(config, std::cout, std::cerr);
  if (stack.sub->parsed()) return nanomrac::cli::run_stack(stack, std::cin, std::cout, std::cerr);
  return 2;
}
