#pragma once
// The gateway's run book (docs/runs.md): the lab's context of its runs and its experiment
// presets, kept in a directory (--state-dir) so that a restart loses nothing.
//
//   presets/{id}/v{N}.json   one file per version of a preset (lab.proto's Preset as JSON)
//   runs/{run_id}.json       one file per run: lab.proto's Run as the gateway last saw it (spec,
//                            summary) with its notes, preset and version, start and end
//
// Each file is written whole to a temporary name, synced and renamed over the old one: a
// crash leaves the old or the new version, never half of one. Everything is read once, at
// construction; a file that does not parse is named in the log and skipped (kept on disk).
// Without a directory the book is kept in memory only (said at start).
//
// The book has no gRPC in it (lab_service.cpp maps its errors onto status codes): it checks
// what it is given and throws BookError naming the field, the value and the rule.
#include <cstdint>
#include <functional>
#include <map>
#include <mutex>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include "nanomrac/lab/v1/lab.pb.h"

namespace nanomrac::gateway {

namespace v1 = ::nanomrac::lab::v1;

struct BookError : std::runtime_error {
  enum class Kind { kInvalid, kNotFound, kExists, kConflict, kFull, kStorage };
  BookError(Kind k, const std::string& what) : std::runtime_error(what), kind(k) {}
  Kind kind;
};

/// "presets/{id}" -> id; throws BookError kInvalid naming `field` (id: 1-48 of a-z 0-9 . _ -,
/// starting with a letter or a digit).
std::string parse_preset_name(const std::string& name, const std::string& field);
/// id -> "presets/{id}" (the id checked as above).
std::string preset_name(const std::string& id, const std::string& field = "preset_id");
/// The notes' rules (lab.proto's RunNotes): lengths, no control characters (notes: lines and
/// tabs allowed), tags 1-32 of A-Z a-z 0-9 . _ - and at most 16; tags come back sorted and
/// unique. Throws BookError kInvalid naming `field`.
v1::RunNotes checked_notes(const v1::RunNotes& n, const std::string& field);
/// A tag's rule alone (a filter's tags, add_tags): throws BookError kInvalid naming `field`.
void check_tag(const std::string& tag, const std::string& field);

/// ListRunsRequest's filters, checked (every one given must hold).
struct RunFilter {
  std::int64_t since_unix_ms = 0, until_unix_ms = 0;
  std::string preset;  // presets/{id}
  std::vector<std::string> tags;
  std::string sample, operator_name, text;  // lower case
  std::vector<v1::RunEnd> outcome;
  v1::Reference reference = v1::REFERENCE_UNSPECIFIED;
  /// Throws BookError kInvalid naming the request's field.
  static RunFilter from(const v1::ListRunsRequest& r);
  [[nodiscard]] bool matches(const v1::Run& run) const;
};

class RunBook {
 public:
  static constexpr std::size_t kMaxPresets = 1000;
  static constexpr std::size_t kMaxVersions = 1000;  // of one preset
  /// "" = in memory only. Creates the directory; throws BookError kStorage when it cannot.
  explicit RunBook(std::string dir);

  [[nodiscard]] bool persistent() const { return !dir_.empty(); }
  [[nodiscard]] const std::string& directory() const { return dir_; }

  // ---- presets ----
  /// A new preset at version 1: its spec checked (lab::from_proto, loop::validate), its notes
  /// checked. kExists when the id is taken.
  v1::Preset create_preset(const std::string& id, const v1::Preset& in, const std::string& who, std::int64_t now_ms);
  /// The next version of presets/{id} (kNotFound; kConflict when expected_version is given
  /// and is not the latest).
  v1::Preset update_preset(const std::string& name, const v1::Preset& in, std::uint32_t expected_version,
                           const std::string& who, std::int64_t now_ms);
  /// version 0: the latest. kNotFound naming what is there.
  [[nodiscard]] v1::Preset preset(const std::string& name, std::uint32_t version = 0) const;
  /// By name, each its latest version, with its run count.
  [[nodiscard]] std::vector<v1::Preset> presets() const;
  /// Every version; the number deleted (kNotFound).
  std::uint32_t delete_preset(const std::string& name);

  // ---- runs ----
  /// The run's context as it starts (revision 1, made at `now_ms`): notes checked; operator "" -> `who`.
  v1::Run note_start(std::uint64_t run_id, const std::string& preset, std::uint32_t preset_version,
                     const v1::RunNotes& notes, const std::string& who, std::int64_t now_ms);
  /// The loop's side of a run (spec, clock, summary, ...), as the gateway sees it now: kept
  /// when it differs from what the book has (the book's own fields untouched; the end time
  /// kept from the first sync that has one: live.ended_unix_ms, else `now_ms` when its summary
  /// first appears). Returns whether anything was written.
  /// durable: each file fsynced before it replaces the old one.
  bool sync(const v1::Run& live, std::int64_t now_ms, bool durable = true);
  /// A new revision of a run's notes (UpdateRunNotesRequest's mask, add and remove).
  /// kNotFound for a run the book does not have.
  v1::Run update_notes(std::uint64_t run_id, const v1::UpdateRunNotesRequest& req, const std::string& who,
                       std::int64_t now_ms);
  /// The book's fields of the run (notes, preset, times) set on `out` (a run it has).
  void decorate(v1::Run& out) const;
  /// The same from the book's copy `kept` (nullptr: a run the book does not have), without the
  /// book's lock: for a visit's callback.
  static void decorate_with(const v1::Run* kept, v1::Run& out);
  [[nodiscard]] std::optional<v1::Run> run(std::uint64_t run_id) const;
  [[nodiscard]] std::size_t run_count() const;
  /// Calls `f` on each run with an id below `below`, newest first, while it returns true (the
  /// book locked: `f` must not call the book).
  void visit(std::uint64_t below, const std::function<bool(const v1::Run&)>& f) const;

 private:
  void write(const std::string& rel, const google::protobuf::Message& m, bool durable = true) const;  // kStorage
  void load();
  [[nodiscard]] std::uint32_t runs_of(const std::string& preset) const;  // mu_ held
  std::string dir_;
  mutable std::mutex mu_;
  std::map<std::string, std::vector<v1::Preset>> presets_;  // by id; versions 1..N in order
  std::map<std::uint64_t, v1::Run> runs_;
};

}  // namespace nanomrac::gateway
