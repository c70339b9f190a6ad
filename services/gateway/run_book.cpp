// The gateway's run book (run_book.hpp): presets and the runs' context, on disk as JSON.
#include "run_book.hpp"

#include <fcntl.h>
#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <set>
#include <sstream>

#include <google/protobuf/util/json_util.h>
#include <spdlog/spdlog.h>

#include "lab/convert.hpp"
#include "loop/run_spec.hpp"

namespace nanomrac::gateway {

namespace fs = std::filesystem;
using Kind = BookError::Kind;

namespace {

constexpr std::size_t kMaxSample = 128, kMaxOperator = 64, kMaxNotes = 2048, kMaxTags = 16, kMaxTag = 32,
                      kMaxDescription = 512, kMaxId = 48;

BookError invalid(const std::string& m) { return {Kind::kInvalid, m}; }

std::string shown(const std::string& s) { return s.size() > 60 ? s.substr(0, 60) + "..." : s; }

bool id_char(unsigned char c) { return (c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') || c == '.' || c == '_' || c == '-'; }
bool tag_char(unsigned char c) { return std::isalnum(c) != 0 || c == '.' || c == '_' || c == '-'; }

void check_id(const std::string& id, const std::string& field) {
  if (id.empty() || id.size() > kMaxId || !std::isalnum(static_cast<unsigned char>(id[0])) ||
      std::isupper(static_cast<unsigned char>(id[0])) || !std::all_of(id.begin(), id.end(), id_char))
    throw invalid(field + " = '" + shown(id) + "': a preset's id is 1-" + std::to_string(kMaxId) +
                  " of a-z 0-9 . _ -, starting with a letter or a digit");
}

// Text of at most `max` bytes without control characters (lines and tabs where `lines`).
void check_text(const std::string& s, std::size_t max, bool lines, const std::string& field) {
  if (s.size() > max)
    throw invalid(field + ": " + std::to_string(s.size()) + " bytes, at most " + std::to_string(max));
  for (std::size_t i = 0; i < s.size(); ++i) {
    const auto c = static_cast<unsigned char>(s[i]);
    if ((c < 0x20 && !(lines && (c == '\n' || c == '\t'))) || c == 0x7f)
      throw invalid(field + ": a control character (0x" + std::to_string(c) + " at byte " + std::to_string(i) +
                    ") is not allowed" + (lines ? " (lines and tabs are)" : ""));
  }
}

std::string lower(std::string s) {
  std::transform(s.begin(), s.end(), s.begin(), [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return s;
}
bool contains(const std::string& hay, const std::string& needle_lower) {
  return needle_lower.empty() || lower(hay).find(needle_lower) != std::string::npos;
}

std::string to_json(const google::protobuf::Message& m) {
  google::protobuf::util::JsonPrintOptions o;
  o.add_whitespace = true;
  o.preserve_proto_field_names = true;
  std::string out;
  const auto st = google::protobuf::util::MessageToJsonString(m, &out, o);
  if (!st.ok()) throw BookError(Kind::kStorage, "cannot write the run book's JSON: " + st.ToString());
  return out;
}

bool from_json(const std::string& text, google::protobuf::Message& m, std::string& why) {
  google::protobuf::util::JsonParseOptions o;
  o.ignore_unknown_fields = true;  // a newer gateway's fields do not make an older one lose the file
  const auto st = google::protobuf::util::JsonStringToMessage(text, &m, o);
  if (!st.ok()) why = st.ToString();
  return st.ok();
}

std::string read_all(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

std::string tags_text(const v1::RunNotes& n) {
  std::string t;
  for (const auto& x : n.tags()) t += (t.empty() ? "" : ",") + x;
  return t;
}

}  // namespace

std::string parse_preset_name(const std::string& name, const std::string& field) {
  const std::string prefix = "presets/";
  if (name.rfind(prefix, 0) != 0)
    throw invalid(field + " = '" + shown(name) + "' is not a preset's name (presets/{id})");
  const std::string id = name.substr(prefix.size());
  check_id(id, field);
  return id;
}

std::string preset_name(const std::string& id, const std::string& field) {
  check_id(id, field);
  return "presets/" + id;
}

void check_tag(const std::string& tag, const std::string& field) {
  if (tag.empty() || tag.size() > kMaxTag ||
      !std::all_of(tag.begin(), tag.end(), [](unsigned char c) { return tag_char(c); }))
    throw invalid(field + " = '" + shown(tag) + "': a tag is 1-" + std::to_string(kMaxTag) + " of A-Z a-z 0-9 . _ -");
}

v1::RunNotes checked_notes(const v1::RunNotes& n, const std::string& field) {
  check_text(n.sample(), kMaxSample, false, field + ".sample");
  check_text(n.operator_(), kMaxOperator, false, field + ".operator");
  check_text(n.notes(), kMaxNotes, true, field + ".notes");
  std::set<std::string> tags;
  for (int i = 0; i < n.tags_size(); ++i) {
    check_tag(n.tags(i), field + ".tags[" + std::to_string(i) + "]");
    tags.insert(n.tags(i));
  }
  if (tags.size() > kMaxTags)
    throw invalid(field + ".tags: " + std::to_string(tags.size()) + " tags, at most " + std::to_string(kMaxTags));
  v1::RunNotes out = n;
  out.clear_tags();
  for (const auto& t : tags) out.add_tags(t);
  return out;
}

RunFilter RunFilter::from(const v1::ListRunsRequest& r) {
  RunFilter f;
  if (r.since_unix_ms() < 0) throw invalid("since_unix_ms = " + std::to_string(r.since_unix_ms()) + " is negative");
  if (r.until_unix_ms() < 0) throw invalid("until_unix_ms = " + std::to_string(r.until_unix_ms()) + " is negative");
  if (r.since_unix_ms() != 0 && r.until_unix_ms() != 0 && r.until_unix_ms() <= r.since_unix_ms())
    throw invalid("until_unix_ms = " + std::to_string(r.until_unix_ms()) + " is not after since_unix_ms = " +
                  std::to_string(r.since_unix_ms()));
  f.since_unix_ms = r.since_unix_ms();
  f.until_unix_ms = r.until_unix_ms();
  if (!r.preset().empty()) f.preset = "presets/" + parse_preset_name(r.preset(), "preset");
  for (int i = 0; i < r.tags_size(); ++i) {
    check_tag(r.tags(i), "tags[" + std::to_string(i) + "]");
    f.tags.push_back(r.tags(i));
  }
  check_text(r.sample(), kMaxSample, false, "sample");
  check_text(r.operator_(), kMaxOperator, false, "operator");
  check_text(r.text(), kMaxNotes, false, "text");
  f.sample = lower(r.sample());
  f.operator_name = lower(r.operator_());
  f.text = lower(r.text());
  for (int i = 0; i < r.outcome_size(); ++i) {
    if (!v1::RunEnd_IsValid(r.outcome(i)))
      throw invalid("outcome[" + std::to_string(i) + "] = " + std::to_string(r.outcome(i)) + " is not a RunEnd");
    f.outcome.push_back(static_cast<v1::RunEnd>(r.outcome(i)));
  }
  if (!v1::Reference_IsValid(r.reference()))
    throw invalid("reference = " + std::to_string(r.reference()) + " is not a Reference");
  f.reference = r.reference();
  return f;
}

bool RunFilter::matches(const v1::Run& run) const {
  if (since_unix_ms != 0 && run.started_unix_ms() < since_unix_ms) return false;
  if (until_unix_ms != 0 && run.started_unix_ms() >= until_unix_ms) return false;
  if (!preset.empty() && run.preset() != preset) return false;
  for (const auto& t : tags)
    if (std::find(run.notes().tags().begin(), run.notes().tags().end(), t) == run.notes().tags().end()) return false;
  if (!contains(run.notes().sample(), sample)) return false;
  if (!operator_name.empty() && lower(run.notes().operator_()) != operator_name) return false;
  if (!outcome.empty()) {
    const v1::RunEnd end = run.active() || !run.has_summary() ? v1::RUN_END_UNSPECIFIED : run.summary().end();
    if (std::find(outcome.begin(), outcome.end(), end) == outcome.end()) return false;
  }
  if (reference != v1::REFERENCE_UNSPECIFIED && run.spec().reference() != reference) return false;
  if (!text.empty() && !contains(run.notes().notes(), text) && !contains(run.notes().sample(), text) &&
      !contains(tags_text(run.notes()), text))
    return false;
  return true;
}

RunBook::RunBook(std::string dir) : dir_(std::move(dir)) {
  if (dir_.empty()) return;
  std::error_code ec;
  for (const char* sub : {"presets", "runs"}) {
    fs::create_directories(fs::path(dir_) / sub, ec);
    if (ec) throw BookError(Kind::kStorage, "--state-dir " + dir_ + ": cannot create " + sub + "/: " + ec.message());
  }
  load();
}

void RunBook::load() {
  std::error_code ec;
  std::size_t skipped = 0;
  for (const auto& d : fs::directory_iterator(fs::path(dir_) / "presets", ec)) {
    if (!d.is_directory()) continue;
    const std::string id = d.path().filename().string();
    try {
      check_id(id, "presets/");
    } catch (const BookError&) {
      continue;
    }
    std::map<std::uint32_t, v1::Preset> versions;
    for (const auto& f : fs::directory_iterator(d.path(), ec)) {
      if (f.path().extension() != ".json") continue;
      v1::Preset p;
      std::string why;
      if (!from_json(read_all(f.path()), p, why) || p.version() == 0 || p.name() != "presets/" + id) {
        spdlog::warn("mrac-gateway: run book: {} skipped ({})", f.path().string(), why.empty() ? "not this preset's" : why);
        ++skipped;
        continue;
      }
      versions[p.version()] = p;
    }
    // Versions 1..N without a hole (a hole: the versions after it are set aside, named).
    std::vector<v1::Preset> list;
    for (auto& [v, p] : versions) {
      if (v != list.size() + 1) {
        spdlog::warn("mrac-gateway: run book: presets/{} has no version {}: versions from {} on not loaded", id,
                     list.size() + 1, v);
        break;
      }
      list.push_back(std::move(p));
    }
    if (!list.empty()) presets_[id] = std::move(list);
  }
  for (const auto& f : fs::directory_iterator(fs::path(dir_) / "runs", ec)) {
    if (f.path().extension() != ".json") continue;
    v1::Run r;
    std::string why;
    if (!from_json(read_all(f.path()), r, why) || r.run_id() == 0 || f.path().stem() != std::to_string(r.run_id())) {
      spdlog::warn("mrac-gateway: run book: {} skipped ({})", f.path().string(), why.empty() ? "not that run's" : why);
      ++skipped;
      continue;
    }
    runs_[r.run_id()] = std::move(r);
  }
  spdlog::info("mrac-gateway: run book {}: {} presets, {} runs{}", dir_, presets_.size(), runs_.size(),
               skipped ? " (" + std::to_string(skipped) + " files skipped: see above)" : "");
}

void RunBook::write(const std::string& rel, const google::protobuf::Message& m, bool durable) const {
  if (dir_.empty()) return;
  const fs::path path = fs::path(dir_) / rel;
  const fs::path tmp = path.parent_path() / ("." + path.filename().string() + ".tmp");
  std::error_code ec;
  fs::create_directories(path.parent_path(), ec);
  const std::string text = to_json(m);
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  bool ok = fd >= 0;
  std::size_t done = 0;
  while (ok && done < text.size()) {
    const ssize_t n = ::write(fd, text.data() + done, text.size() - done);
    if (n < 0 && errno == EINTR) continue;
    ok = n > 0;
    if (ok) done += static_cast<std::size_t>(n);
  }
  const int err = ok ? (!durable || ::fsync(fd) == 0 ? 0 : errno) : errno;
  if (fd >= 0) ::close(fd);
  if (!ok || err != 0 || std::rename(tmp.c_str(), path.c_str()) != 0) {
    const std::string why = std::strerror(err != 0 ? err : errno);
    fs::remove(tmp, ec);
    throw BookError(Kind::kStorage, "the run book cannot write " + path.string() + ": " + why);
  }
}

// ---------------------------------------------------------------- presets

namespace {
v1::Preset checked_preset(const v1::Preset& in, const std::string& field) {
  check_text(in.description(), kMaxDescription, true, field + ".description");
  try {
    const loop::RunSpec spec = lab::from_proto(in.spec(), field + ".spec");
    loop::validate(spec, true);
    loop::validate_change_time(spec);
  } catch (const std::invalid_argument& e) {
    const std::string what = e.what();
    throw invalid(what.rfind(field, 0) == 0 ? what : field + ".spec: " + what);
  }
  v1::Preset out;
  out.set_description(in.description());
  *out.mutable_spec() = in.spec();
  *out.mutable_notes() = checked_notes(in.notes(), field + ".notes");
  if (!out.notes().operator_().empty()) throw invalid(field + ".notes.operator: a preset has no operator (a run has)");
  if (!out.notes().notes().empty()) throw invalid(field + ".notes.notes: a preset's text is its description");
  return out;
}
}  // namespace

std::uint32_t RunBook::runs_of(const std::string& preset) const {
  std::uint32_t n = 0;
  for (const auto& [id, r] : runs_) n += r.preset() == preset ? 1 : 0;
  return n;
}

v1::Preset RunBook::create_preset(const std::string& id, const v1::Preset& in, const std::string& who,
                                  std::int64_t now_ms) {
  const std::string name = preset_name(id);
  bool builtin = true;
  try {
    (void)loop::preset(id);
  } catch (const std::invalid_argument&) {
    builtin = false;
  }
  if (builtin) throw invalid("preset_id = '" + id + "' is a built-in preset's name (RunSpec.preset): choose another");
  v1::Preset p = checked_preset(in, "preset");
  std::lock_guard lk(mu_);
  if (presets_.count(id) != 0)
    throw BookError(Kind::kExists, name + " exists (version " + std::to_string(presets_[id].size()) +
                                       "): UpdatePreset makes a new version of it");
  if (presets_.size() >= kMaxPresets)
    throw BookError(Kind::kFull, "the run book holds " + std::to_string(kMaxPresets) + " presets, its most: delete one first");
  p.set_name(name);
  p.set_version(1);
  p.set_updated_by(who);
  p.set_created_unix_ms(now_ms);
  p.set_updated_unix_ms(now_ms);
  write("presets/" + id + "/v1.json", p);
  presets_[id].push_back(p);
  p.set_runs(runs_of(name));
  return p;
}

v1::Preset RunBook::update_preset(const std::string& name, const v1::Preset& in, std::uint32_t expected_version,
                                  const std::string& who, std::int64_t now_ms) {
  const std::string id = parse_preset_name(name, "preset.name");
  v1::Preset p = checked_preset(in, "preset");
  std::lock_guard lk(mu_);
  auto it = presets_.find(id);
  if (it == presets_.end()) throw BookError(Kind::kNotFound, name + ": no such preset (CreatePreset makes one)");
  auto& versions = it->second;
  if (expected_version != 0 && expected_version != versions.size())
    throw BookError(Kind::kConflict, name + ": expected_version = " + std::to_string(expected_version) +
                                         ", but its latest version is " + std::to_string(versions.size()) +
                                         " (updated by " + versions.back().updated_by() + ")");
  if (versions.size() >= kMaxVersions)
    throw BookError(Kind::kFull, name + " has " + std::to_string(kMaxVersions) + " versions, its most");
  p.set_name(name);
  p.set_version(static_cast<std::uint32_t>(versions.size() + 1));
  p.set_updated_by(who);
  p.set_created_unix_ms(versions.front().created_unix_ms());
  p.set_updated_unix_ms(now_ms);
  write("presets/" + id + "/v" + std::to_string(p.version()) + ".json", p);
  versions.push_back(p);
  p.set_runs(runs_of(name));
  return p;
}

v1::Preset RunBook::preset(const std::string& name, std::uint32_t version) const {
  const std::string id = parse_preset_name(name, "name");
  std::lock_guard lk(mu_);
  const auto it = presets_.find(id);
  if (it == presets_.end()) {
    std::string known;
    for (const auto& [k, v] : presets_) known += (known.empty() ? "" : ", ") + k;
    throw BookError(Kind::kNotFound,
                    name + ": no such preset (" + (known.empty() ? std::string("none kept") : "kept: " + known) + ")");
  }
  if (version > it->second.size())
    throw BookError(Kind::kNotFound, name + ": no version " + std::to_string(version) + " (its versions: 1 to " +
                                         std::to_string(it->second.size()) + ")");
  v1::Preset p = it->second[version == 0 ? it->second.size() - 1 : version - 1];
  p.set_runs(runs_of(p.name()));
  return p;
}

std::vector<v1::Preset> RunBook::presets() const {
  std::lock_guard lk(mu_);
  std::vector<v1::Preset> out;
  for (const auto& [id, v] : presets_) {
    out.push_back(v.back());
    out.back().set_runs(runs_of(out.back().name()));
  }
  return out;
}

std::uint32_t RunBook::delete_preset(const std::string& name) {
  const std::string id = parse_preset_name(name, "name");
  std::lock_guard lk(mu_);
  const auto it = presets_.find(id);
  if (it == presets_.end()) throw BookError(Kind::kNotFound, name + ": no such preset");
  const auto n = static_cast<std::uint32_t>(it->second.size());
  if (!dir_.empty()) {
    std::error_code ec;
    fs::remove_all(fs::path(dir_) / "presets" / id, ec);
    if (ec) throw BookError(Kind::kStorage, "the run book cannot delete presets/" + id + ": " + ec.message());
  }
  presets_.erase(it);
  return n;
}

// ---------------------------------------------------------------- runs

v1::Run RunBook::note_start(std::uint64_t run_id, const std::string& preset, std::uint32_t preset_version,
                            const v1::RunNotes& notes, const std::string& who, std::int64_t now_ms) {
  v1::RunNotes n = checked_notes(notes, "notes");
  if (n.operator_().empty()) n.set_operator_(who);
  std::lock_guard lk(mu_);
  v1::Run& r = runs_[run_id];
  r.set_run_id(run_id);
  r.set_name(lab::run_name(run_id));
  if (r.started_unix_ms() == 0) r.set_started_unix_ms(static_cast<std::int64_t>(run_id / 1000));
  *r.mutable_notes() = n;
  r.set_preset(preset);
  r.set_preset_version(preset_version);
  r.set_notes_revision(1);
  r.set_notes_edited_by(who);
  r.set_notes_edited_unix_ms(now_ms);
  write("runs/" + std::to_string(run_id) + ".json", r);
  return r;
}

bool RunBook::sync(const v1::Run& live, std::int64_t now_ms, bool durable) {
  if (live.run_id() == 0) return false;
  const std::int64_t live_end = live.ended_unix_ms();
  std::lock_guard lk(mu_);
  const auto it = runs_.find(live.run_id());
  v1::Run next = it != runs_.end() ? it->second : v1::Run{};
  v1::Run theirs = live;  // the loop's side only
  theirs.clear_notes();
  theirs.clear_preset();
  theirs.clear_preset_version();
  theirs.clear_started_unix_ms();
  theirs.clear_ended_unix_ms();
  theirs.clear_notes_revision();
  theirs.clear_notes_edited_by();
  theirs.clear_notes_edited_unix_ms();
  v1::Run ours = next;
  ours.clear_notes();
  ours.clear_preset();
  ours.clear_preset_version();
  ours.clear_started_unix_ms();
  ours.clear_ended_unix_ms();
  ours.clear_notes_revision();
  ours.clear_notes_edited_by();
  ours.clear_notes_edited_unix_ms();
  if (it != runs_.end() && ours.SerializeAsString() == theirs.SerializeAsString()) return false;
  const v1::Run mine = next;
  next = theirs;
  next.mutable_notes()->CopyFrom(mine.notes());
  next.set_preset(mine.preset());
  next.set_preset_version(mine.preset_version());
  next.set_notes_revision(mine.notes_revision());
  next.set_notes_edited_by(mine.notes_edited_by());
  next.set_notes_edited_unix_ms(mine.notes_edited_unix_ms());
  next.set_started_unix_ms(mine.started_unix_ms() != 0 ? mine.started_unix_ms()
                                                       : static_cast<std::int64_t>(live.run_id() / 1000));
  next.set_ended_unix_ms(mine.ended_unix_ms() != 0   ? mine.ended_unix_ms()
                         : live_end != 0               ? live_end
                         : !live.active() && live.has_summary() ? now_ms
                                                                : 0);
  write("runs/" + std::to_string(live.run_id()) + ".json", next, durable);
  runs_[live.run_id()] = std::move(next);
  return true;
}

v1::Run RunBook::update_notes(std::uint64_t run_id, const v1::UpdateRunNotesRequest& req, const std::string& who,
                              std::int64_t now_ms) {
  static const std::set<std::string> kFields{"sample", "operator", "notes", "tags"};
  std::set<std::string> mask;
  for (int i = 0; i < req.update_mask_size(); ++i) {
    if (kFields.count(req.update_mask(i)) == 0)
      throw invalid("update_mask[" + std::to_string(i) + "] = '" + shown(req.update_mask(i)) +
                    "' is not one of: sample, operator, notes, tags");
    mask.insert(req.update_mask(i));
  }
  if (mask.empty() && req.add_tags_size() == 0 && req.remove_tags_size() == 0) mask = kFields;
  const v1::RunNotes given = checked_notes(req.notes(), "notes");
  for (int i = 0; i < req.add_tags_size(); ++i) check_tag(req.add_tags(i), "add_tags[" + std::to_string(i) + "]");
  for (int i = 0; i < req.remove_tags_size(); ++i)
    check_tag(req.remove_tags(i), "remove_tags[" + std::to_string(i) + "]");
  std::lock_guard lk(mu_);
  const auto it = runs_.find(run_id);
  if (it == runs_.end())
    throw BookError(Kind::kNotFound, lab::run_name(run_id) + ": not in the run book (it keeps the runs this gateway saw)");
  v1::Run next = it->second;
  v1::RunNotes n = next.notes();
  if (mask.count("sample")) n.set_sample(given.sample());
  if (mask.count("operator")) n.set_operator_(given.operator_());
  if (mask.count("notes")) n.set_notes(given.notes());
  if (mask.count("tags")) *n.mutable_tags() = given.tags();
  for (const auto& t : req.add_tags()) n.add_tags(t);
  std::set<std::string> drop(req.remove_tags().begin(), req.remove_tags().end());
  v1::RunNotes kept = n;
  kept.clear_tags();
  for (const auto& t : n.tags())
    if (drop.count(t) == 0) kept.add_tags(t);
  *next.mutable_notes() = checked_notes(kept, "notes");  // sorted, unique, at most 16
  next.set_notes_revision(next.notes_revision() + 1);
  next.set_notes_edited_by(who);
  next.set_notes_edited_unix_ms(now_ms);
  write("runs/" + std::to_string(run_id) + ".json", next);
  it->second = next;
  return next;
}

void RunBook::decorate(v1::Run& out) const {
  std::lock_guard lk(mu_);
  const auto it = runs_.find(out.run_id());
  decorate_with(it == runs_.end() ? nullptr : &it->second, out);
}

void RunBook::decorate_with(const v1::Run* kept, v1::Run& out) {
  const std::int64_t started = static_cast<std::int64_t>(out.run_id() / 1000);
  if (kept == nullptr) {
    out.set_started_unix_ms(started);
    return;
  }
  const v1::Run& r = *kept;
  *out.mutable_notes() = r.notes();
  out.set_preset(r.preset());
  out.set_preset_version(r.preset_version());
  out.set_started_unix_ms(r.started_unix_ms() != 0 ? r.started_unix_ms() : started);
  out.set_ended_unix_ms(r.ended_unix_ms());
  out.set_notes_revision(r.notes_revision());
  out.set_notes_edited_by(r.notes_edited_by());
  out.set_notes_edited_unix_ms(r.notes_edited_unix_ms());
}

std::optional<v1::Run> RunBook::run(std::uint64_t run_id) const {
  std::lock_guard lk(mu_);
  const auto it = runs_.find(run_id);
  if (it == runs_.end()) return std::nullopt;
  return it->second;
}

void RunBook::visit(std::uint64_t below, const std::function<bool(const v1::Run&)>& f) const {
  std::lock_guard lk(mu_);
  for (auto it = std::make_reverse_iterator(runs_.lower_bound(below)); it != runs_.rend(); ++it)
    if (!f(it->second)) return;
}

std::size_t RunBook::run_count() const {
  std::lock_guard lk(mu_);
  return runs_.size();
}

}  // namespace nanomrac::gateway
