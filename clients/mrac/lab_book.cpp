// `mrac lab`'s side of the gateway's run book (docs/runs.md): experiment presets (preset
// create|update|show|list|delete), a run's notes (run notes; the --sample, --operator,
// --notes and --tag flags of the commands that start runs) and the run list with its filters.
#include <algorithm>
#include <cctype>
#include <cmath>
#include <ctime>
#include <iomanip>

#include "lab_client.hpp"
#include "loop/run_spec.hpp"

namespace nanomrac::cli::labcli {

namespace {

std::int64_t now_ms() {
  return std::chrono::duration_cast<std::chrono::milliseconds>(std::chrono::system_clock::now().time_since_epoch())
      .count();
}

std::string utc(std::int64_t unix_ms) {
  if (unix_ms <= 0) return "-";
  const std::time_t t = static_cast<std::time_t>(unix_ms / 1000);
  std::tm tm{};
  gmtime_r(&t, &tm);
  char b[32];
  std::strftime(b, sizeof b, "%Y-%m-%d %H:%M:%S", &tm);
  return b;
}

std::string joined(const google::protobuf::RepeatedPtrField<std::string>& v) {
  std::string s;
  for (const auto& x : v) s += (s.empty() ? "" : ",") + x;
  return s;
}

// The set fields of a spec, as compact JSON.
std::string spec_text(const v1::RunSpec& s) {
  std::string out;
  google::protobuf::util::JsonPrintOptions o;
  o.preserve_proto_field_names = true;
  (void)google::protobuf::util::MessageToJsonString(s, &out, o);
  return out;
}

void print_preset(std::ostream& out, const v1::Preset& p) {
  out << p.name() << " version " << p.version() << ", updated by " << p.updated_by() << " at " << utc(p.updated_unix_ms())
      << " UTC (created " << utc(p.created_unix_ms()) << "), " << p.runs() << " runs started from it\n";
  if (!p.description().empty()) out << "  " << p.description() << "\n";
  out << "  spec " << spec_text(p.spec()) << "\n";
  if (!p.notes().sample().empty() || p.notes().tags_size() > 0)
    out << "  runs get sample '" << p.notes().sample() << "', tags " << joined(p.notes().tags()) << "\n";
}

v1::RunEnd outcome_of(const std::string& name) {
  if (name == "active") return v1::RUN_END_UNSPECIFIED;
  if (name == "completed") return v1::RUN_END_COMPLETED;
  if (name == "stopped") return v1::RUN_END_STOPPED;
  if (name == "fault") return v1::RUN_END_FAULT;
  if (name == "aborted") return v1::RUN_END_ABORTED;
  if (name == "lost") return v1::RUN_END_LOST;
  throw Failure{2, "--outcome '" + name + "' is unknown (allowed: completed, stopped, fault, aborted, lost, active)"};
}

v1::Reference kind_of(const std::string& name) {
  static const std::pair<const char*, v1::Reference> kinds[] = {
      {"triangle", v1::REFERENCE_TRIANGLE}, {"sine", v1::REFERENCE_SINE},   {"raster", v1::REFERENCE_RASTER},
      {"move", v1::REFERENCE_MOVE},         {"table", v1::REFERENCE_TABLE}, {"excitation", v1::REFERENCE_EXCITATION}};
  for (const auto& [n, r] : kinds)
    if (name == n) return r;
  throw Failure{2, "--kind '" + name + "' is unknown (allowed: triangle, sine, raster, move, table, excitation)"};
}

std::string kind_name(const v1::Run& r) {
  switch (r.spec().reference()) {
    case v1::REFERENCE_SINE: return "sine";
    case v1::REFERENCE_RASTER: return "raster";
    case v1::REFERENCE_MOVE: return "move";
    case v1::REFERENCE_TABLE: return "table";
    case v1::REFERENCE_EXCITATION: return "ident";
    default: return "triangle";
  }
}

v1::Preset preset_of(const LabCommand& c, CLI::App* sub) {
  if (sub->count("--preset") > 0 && !builtin_preset(c.preset))
    throw Failure{2, "--preset '" + c.preset +
                         "': a preset's base is a built-in preset (payload-step, stationary-1, stationary-2, stationary-3)"};
  v1::Preset p;
  *p.mutable_spec() = spec_of(c, sub);
  p.set_description(c.description);
  *p.mutable_notes() = notes_of(c);  // (preset create/update have no --operator or --notes)
  return p;
}

int preset_command(Client& cl, const LabCommand& c, std::ostream& out) {
  const auto print = [&](const v1::Preset& p) {
    if (c.json) out << json_of(p) << "\n";
    else print_preset(out, p);
  };
  if (c.preset_create->parsed()) {
    v1::CreatePresetRequest req;
    req.set_request_id(c.request_id.empty() ? request_id() : c.request_id);
    const std::string ref = preset_ref(c.preset_name);
    req.set_preset_id(ref.substr(8));
    *req.mutable_preset() = preset_of(c, c.preset_create);
    print(cl.call<v1::CreatePresetRequest, v1::Preset>("CreatePreset", &v1::Lab::Stub::CreatePreset, req));
    return 0;
  }
  if (c.preset_update->parsed()) {
    v1::GetPresetRequest get;
    get.set_name(preset_ref(c.preset_name));
    const auto latest = cl.call<v1::GetPresetRequest, v1::Preset>("GetPreset", &v1::Lab::Stub::GetPreset, get);
    v1::Preset next = preset_of(c, c.preset_update);
    // The flags given over the latest version (--replace: the flags alone).
    if (!c.replace) {
      v1::RunSpec merged = latest.spec();
      merged.MergeFrom(next.spec());
      *next.mutable_spec() = merged;
    }
    if (c.preset_update->count("--description") == 0) next.set_description(latest.description());
    if (c.preset_update->count("--sample") == 0) next.mutable_notes()->set_sample(latest.notes().sample());
    if (c.preset_update->count("--tag") == 0) *next.mutable_notes()->mutable_tags() = latest.notes().tags();
    next.set_name(latest.name());
    v1::UpdatePresetRequest req;
    req.set_request_id(c.request_id.empty() ? request_id() : c.request_id);
    *req.mutable_preset() = next;
    req.set_expected_version(c.expected_version);
    print(cl.call<v1::UpdatePresetRequest, v1::Preset>("UpdatePreset", &v1::Lab::Stub::UpdatePreset, req));
    return 0;
  }
  if (c.preset_show->parsed()) {
    v1::GetPresetRequest req;
    req.set_name(preset_ref(c.preset_name));
    req.set_version(c.version);
    print(cl.call<v1::GetPresetRequest, v1::Preset>("GetPreset", &v1::Lab::Stub::GetPreset, req));
    return 0;
  }
  if (c.preset_list->parsed()) {
    const auto r = cl.call<v1::ListPresetsRequest, v1::ListPresetsResponse>("ListPresets", &v1::Lab::Stub::ListPresets, {});
    if (c.json) out << json_of(r) << "\n";
    else {
      for (const auto& p : r.presets())
        out << std::left << std::setw(32) << p.name() << " v" << std::setw(4) << p.version() << std::right << std::setw(5)
            << p.runs() << (p.runs() == 1 ? " run   " : " runs  ") << std::left
            << p.description().substr(0, p.description().find('\n')) << "\n" << std::right;
      if (r.presets().empty()) out << "no presets kept on the gateway (mrac lab preset create NAME ...)\n";
    }
    return 0;
  }
  v1::DeletePresetRequest req;
  req.set_request_id(c.request_id.empty() ? request_id() : c.request_id);
  req.set_name(preset_ref(c.preset_name));
  const auto r = cl.call<v1::DeletePresetRequest, v1::DeletePresetResponse>("DeletePreset", &v1::Lab::Stub::DeletePreset, req);
  if (c.json) out << json_of(r) << "\n";
  else out << "deleted " << r.name() << " (" << r.versions() << " versions)\n";
  return 0;
}

int run_notes_command(Client& cl, const LabCommand& c, std::ostream& out) {
  v1::UpdateRunNotesRequest req;
  req.set_request_id(c.request_id.empty() ? request_id() : c.request_id);
  req.set_name(c.run_name.empty() ? "runs/latest" : c.run_name);
  CLI::App* s = c.run_notes;
  if (s->count("--sample")) req.add_update_mask("sample");
  if (s->count("--operator")) req.add_update_mask("operator");
  if (s->count("--notes")) req.add_update_mask("notes");
  if (c.clear_tags) req.add_update_mask("tags");
  req.mutable_notes()->set_sample(c.sample);
  req.mutable_notes()->set_operator_(c.operator_name);
  req.mutable_notes()->set_notes(c.notes);
  for (const auto& t : c.tags) req.add_add_tags(t);
  for (const auto& t : c.untags) req.add_remove_tags(t);
  if (req.update_mask_size() == 0 && req.add_tags_size() == 0 && req.remove_tags_size() == 0)
    throw Failure{2, "run notes: nothing to set (--sample, --operator, --notes, --tag, --untag, --clear-tags)"};
  const auto r = cl.call<v1::UpdateRunNotesRequest, v1::Run>("UpdateRunNotes", &v1::Lab::Stub::UpdateRunNotes, req);
  if (c.json) out << json_of(r) << "\n";
  else print_run(out, r);
  return 0;
}

int run_list_command(Client& cl, const LabCommand& c, std::ostream& out) {
  v1::ListRunsRequest req;
  const std::int64_t now = now_ms();
  if (!c.since.empty()) req.set_since_unix_ms(parse_when(c.since, "--since", now));
  if (!c.until.empty()) req.set_until_unix_ms(parse_when(c.until, "--until", now));
  if (!c.preset_name.empty()) req.set_preset(preset_ref(c.preset_name));
  for (const auto& t : c.tags) req.add_tags(t);
  req.set_sample(c.sample);
  req.set_operator_(c.operator_name);
  req.set_text(c.text);
  if (!c.outcome.empty()) {
    std::stringstream ss(c.outcome);
    for (std::string o; std::getline(ss, o, ',');) req.add_outcome(outcome_of(o));
  }
  if (!c.kind.empty()) req.set_reference(kind_of(c.kind));
  v1::ListRunsResponse all;
  for (;;) {
    auto page = cl.call<v1::ListRunsRequest, v1::ListRunsResponse>("ListRuns", &v1::Lab::Stub::ListRuns, req);
    for (auto& r : *page.mutable_runs())
      if (c.limit == 0 || static_cast<unsigned>(all.runs_size()) < c.limit) *all.add_runs() = std::move(r);
    if (page.next_page_token().empty() || (c.limit != 0 && static_cast<unsigned>(all.runs_size()) >= c.limit)) break;
    req.set_page_token(page.next_page_token());
  }
  if (c.json) {
    out << json_of(all) << "\n";
    return 0;
  }
  for (const auto& r : all.runs()) print_run_line(out, r);
  if (all.runs().empty()) out << "no runs known to the gateway match\n";
  return 0;
}

}  // namespace

bool builtin_preset(const std::string& name) {
  try {
    (void)loop::preset(name);
    return true;
  } catch (const std::invalid_argument&) {
    return false;
  }
}

std::string preset_ref(const std::string& name) {
  if (name.empty()) throw Failure{2, "a preset's name is needed"};
  return name.rfind("presets/", 0) == 0 ? name : "presets/" + name;
}

v1::RunNotes notes_of(const LabCommand& c) {
  v1::RunNotes n;
  n.set_sample(c.sample);
  n.set_operator_(c.operator_name);
  n.set_notes(c.notes);
  for (const auto& t : c.tags) n.add_tags(t);
  return n;
}

void add_notes_flags(CLI::App* sub, LabCommand& c) {
  sub->add_option("--sample", c.sample, "the run's sample (its notes; docs/runs.md)");
  sub->add_option("--operator", c.operator_name, "who runs it (default: the token's name)");
  sub->add_option("--notes", c.notes, "free text kept with the run");
  sub->add_option("--tag", c.tags, "a tag of the run (repeatable)");
}

std::int64_t parse_when(const std::string& text, const std::string& flag, std::int64_t now) {
  // An age: a number and a unit.
  if (!text.empty() && std::isdigit(static_cast<unsigned char>(text[0])) &&
      std::string("smhd").find(text.back()) != std::string::npos &&
      std::all_of(text.begin(), text.end() - 1, [](unsigned char ch) { return std::isdigit(ch) || ch == '.'; })) {
    const double n = std::stod(text.substr(0, text.size() - 1));
    const double unit = text.back() == 's' ? 1 : text.back() == 'm' ? 60 : text.back() == 'h' ? 3600 : 86400;
    return now - static_cast<std::int64_t>(std::llround(n * unit * 1000));
  }
  std::tm tm{};
  int y = 0, mo = 0, d = 0, h = 0, mi = 0, s = 0;
  char sep = 0;
  int got = std::sscanf(text.c_str(), "%4d-%2d-%2d%c%2d:%2d:%2d", &y, &mo, &d, &sep, &h, &mi, &s);
  const bool date_only = got == 3 && text.size() == 10;
  const bool ok = date_only || ((got == 6 || got == 7) && (sep == 'T' || sep == ' '));
  if (!ok || mo < 1 || mo > 12 || d < 1 || d > 31 || h > 23 || mi > 59 || s > 60)
    throw Failure{2, flag + " '" + text + "' is not a time: 2026-12-25, 2026-12-25T10:30[:00] (UTC), or an age: 90s, 30m, 2h, 7d"};
  tm.tm_year = y - 1900;
  tm.tm_mon = mo - 1;
  tm.tm_mday = d;
  tm.tm_hour = h;
  tm.tm_min = mi;
  tm.tm_sec = s;
  return static_cast<std::int64_t>(timegm(&tm)) * 1000;
}

void print_notes(std::ostream& out, const v1::Run& r) {
  out << "  started " << utc(r.started_unix_ms()) << " UTC";
  if (r.ended_unix_ms() > 0) out << ", ended " << utc(r.ended_unix_ms()) << " UTC";
  if (!r.preset().empty()) out << "; from " << r.preset() << " version " << r.preset_version();
  out << "\n";
  if (r.notes_revision() == 0) return;
  const auto& n = r.notes();
  out << "  sample '" << n.sample() << "', operator " << (n.operator_().empty() ? "-" : n.operator_()) << ", tags "
      << (n.tags_size() ? joined(n.tags()) : "-") << " (notes revision " << r.notes_revision() << " by "
      << r.notes_edited_by() << " at " << utc(r.notes_edited_unix_ms()) << " UTC)\n";
  if (!n.notes().empty()) out << "  notes: " << n.notes() << "\n";
}

void print_run_line(std::ostream& out, const v1::Run& r) {
  out << std::left << std::setw(24) << r.name() << " " << utc(r.started_unix_ms()) << "  " << std::setw(9)
      << (r.active() ? "active" : end_name(r.summary().end())) << " " << std::setw(8) << kind_name(r);
  if (!r.preset().empty()) out << " " << r.preset() << " v" << r.preset_version();
  else out << " " << r.spec().preset();
  if (r.has_summary() && r.summary().samples() > 0 && std::isfinite(r.summary().rmse_um()))
    out << "  rmse " << std::setprecision(4) << 1e3 * r.summary().rmse_um() << " nm";
  if (!r.notes().sample().empty()) out << "  sample '" << r.notes().sample() << "'";
  if (r.notes().tags_size() > 0) out << "  [" << joined(r.notes().tags()) << "]";
  if (!r.notes().operator_().empty()) out << "  by " << r.notes().operator_();
  out << "\n" << std::right;
}

void add_book_commands(CLI::App* lab, CLI::App* run, LabCommand& c) {
  // run list's filters
  CLI::App* l = c.run_list;
  l->add_option("--since", c.since, "started at or after: 2026-12-25, 2026-12-25T10:30 (UTC), or an age (30m, 2h, 7d)");
  l->add_option("--until", c.until, "started before (as --since)");
  l->add_option("--preset", c.preset_name, "started from this experiment preset");
  l->add_option("--tag", c.tags, "carries this tag (repeatable: all of them)");
  l->add_option("--sample", c.sample, "its sample contains this (case-insensitive)");
  l->add_option("--operator", c.operator_name, "its operator (case-insensitive)");
  l->add_option("--outcome", c.outcome, "completed, stopped, fault, aborted, lost, active (comma-separated: any)");
  l->add_option("--kind", c.kind, "triangle, sine, raster, move, table, excitation");
  l->add_option("--text", c.text, "its notes, sample or tags contain this (case-insensitive)");
  l->add_option("--limit", c.limit, "at most this many runs (0: all)");

  c.run_notes = run->add_subcommand("notes", "edit a run's notes: sample, operator, notes, tags (operator; no lease)");
  c.run_notes->add_option("RUN", c.run_name, "runs/{id}, a bare id or runs/latest (default: the latest run)");
  c.run_notes->add_option("--sample", c.sample, "its sample");
  c.run_notes->add_option("--operator", c.operator_name, "who ran it");
  c.run_notes->add_option("--notes", c.notes, "its notes (replaced)");
  c.run_notes->add_option("--tag", c.tags, "a tag added (repeatable)");
  c.run_notes->add_option("--untag", c.untags, "a tag removed (repeatable)");
  c.run_notes->add_flag("--clear-tags", c.clear_tags, "remove every tag first");

  c.preset_cmd = lab->add_subcommand("preset", "experiment presets kept on the gateway: named, versioned run specs "
                                               "(create, update, delete: operator; docs/runs.md)");
  c.preset_cmd->require_subcommand(1);
  c.preset_cmd->fallthrough();
  c.preset_create = c.preset_cmd->add_subcommand("create", "a new preset (version 1) from a YAML's experiment and flags");
  c.preset_update = c.preset_cmd->add_subcommand("update", "its next version: the flags given over its latest");
  for (CLI::App* s : {c.preset_create, c.preset_update}) {
    s->add_option("NAME", c.preset_name, "its name: 1-48 of a-z 0-9 . _ - (or presets/NAME)")->required();
    s->add_option("--preset", c.preset, "the built-in preset it starts from (payload-step, stationary-1 ...)");
    add_spec_flags(s, c);
    s->add_option("--description", c.description, "what it is for");
    s->add_option("--sample", c.sample, "the sample its runs get (unless theirs is given)");
    s->add_option("--tag", c.tags, "a tag its runs get (repeatable)");
  }
  c.preset_update->add_flag("--replace", c.replace, "the flags alone, not over the latest version's spec");
  c.preset_update->add_option("--expected-version", c.expected_version,
                              "refused unless this is its latest version (someone else's update in between)");
  c.preset_show = c.preset_cmd->add_subcommand("show", "a preset (its latest version, or --version)");
  c.preset_show->add_option("NAME", c.preset_name)->required();
  c.preset_show->add_option("--version", c.version, "that version (0: the latest)");
  c.preset_list = c.preset_cmd->add_subcommand("list", "the presets, each its latest version");
  c.preset_delete = c.preset_cmd->add_subcommand("delete", "every version of a preset (its runs keep their record)");
  c.preset_delete->add_option("NAME", c.preset_name)->required();
}

int book_command(Client& cl, const LabCommand& c, std::ostream& out, std::ostream& err) {
  (void)err;
  if (c.run_list->parsed()) return run_list_command(cl, c, out);
  if (c.run_notes->parsed()) return run_notes_command(cl, c, out);
  if (c.preset_cmd->parsed()) return preset_command(cl, c, out);
  return -1;
}

}  // namespace nanomrac::cli::labcli
