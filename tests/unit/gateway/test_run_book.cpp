// The gateway's run book (services/gateway/run_book.hpp) without a network: presets and
// their versions, the runs' notes and their revisions, the loop's side kept as it changes,
// the filters of ListRuns, and everything back after a restart (a new book on the same
// directory) — with the files written whole (no temporary left, a broken file skipped).
#include <gtest/gtest.h>

#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <limits>

#include "run_book.hpp"

namespace gw = nanomrac::gateway;
namespace v1 = nanomrac::lab::v1;
namespace fs = std::filesystem;
using Kind = gw::BookError::Kind;

namespace {

struct TempDir {
  fs::path path;
  TempDir() : path(fs::temp_directory_path() / ("nanomrac-book-" + std::to_string(::getpid()) + "-" +
                                                std::to_string(reinterpret_cast<std::uintptr_t>(this)))) {
    fs::remove_all(path);
  }
  ~TempDir() { fs::remove_all(path); }
};

// The kind of BookError `f` throws (and its message in `what`), or nullopt.
template <typename F>
std::optional<Kind> error_of(F&& f, std::string* what = nullptr) {
  try {
    f();
  } catch (const gw::BookError& e) {
    if (what) *what = e.what();
    return e.kind;
  }
  return std::nullopt;
}

v1::Preset tri(double fr_hz, const std::string& description = "") {
  v1::Preset p;
  p.set_description(description);
  p.mutable_spec()->set_preset("stationary-1");
  p.mutable_spec()->set_fr_hz(fr_hz);
  p.mutable_spec()->set_duration_s(2.0);
  p.mutable_notes()->set_sample("grating TGZ1");
  p.mutable_notes()->add_tags("fig10");
  return p;
}

v1::Run live(std::uint64_t id, bool active, std::optional<v1::RunEnd> end = std::nullopt) {
  v1::Run r;
  r.set_run_id(id);
  r.set_name("runs/" + std::to_string(id));
  r.set_active(active);
  r.mutable_spec()->set_preset("payload-step");
  r.mutable_spec()->set_reference(v1::REFERENCE_TRIANGLE);
  if (end) {
    r.mutable_summary()->set_end(*end);
    r.mutable_summary()->set_samples(80000);
  }
  return r;
}

std::size_t temporaries(const fs::path& dir) {
  std::size_t n = 0;
  for (const auto& e : fs::recursive_directory_iterator(dir))
    n += e.path().filename().string().find(".tmp") != std::string::npos ? 1 : 0;
  return n;
}

}  // namespace

TEST(RunBook, PresetsAreVersionedAndCheckedAndComeBackAfterARestart) {
  TempDir d;
  {
    gw::RunBook b(d.path.string());
    const v1::Preset p1 = b.create_preset("tri-50hz", tri(50.0, "Fig. 10 at 50 Hz"), "op1", 1000);
    EXPECT_EQ(p1.name(), "presets/tri-50hz");
    EXPECT_EQ(p1.version(), 1u);
    EXPECT_EQ(p1.updated_by(), "op1");
    EXPECT_EQ(p1.created_unix_ms(), 1000);
    EXPECT_EQ(error_of([&] { b.create_preset("tri-50hz", tri(60.0), "op2", 2000); }), Kind::kExists);
    const v1::Preset p2 = b.update_preset("presets/tri-50hz", tri(60.0, "now 60 Hz"), 1, "op2", 3000);
    EXPECT_EQ(p2.version(), 2u);
    EXPECT_EQ(p2.created_unix_ms(), 1000);
    EXPECT_EQ(p2.updated_unix_ms(), 3000);
    std::string why;
    EXPECT_EQ(error_of([&] { b.update_preset("presets/tri-50hz", tri(70.0), 1, "op3", 4000); }, &why), Kind::kConflict);
    EXPECT_NE(why.find("expected_version = 1, but its latest version is 2 (updated by op2)"), std::string::npos) << why;
    EXPECT_EQ(b.preset("presets/tri-50hz").spec().fr_hz(), 60.0);
    EXPECT_EQ(b.preset("presets/tri-50hz", 1).spec().fr_hz(), 50.0);
    EXPECT_EQ(error_of([&] { (void)b.preset("presets/tri-50hz", 3); }, &why), Kind::kNotFound);
    EXPECT_NE(why.find("its versions: 1 to 2"), std::string::npos) << why;
    b.create_preset("afm.scan_1", tri(10.0), "op1", 5000);
    ASSERT_EQ(b.presets().size(), 2u);
    EXPECT_EQ(b.presets()[0].name(), "presets/afm.scan_1");
    EXPECT_EQ(b.presets()[1].version(), 2u);
    EXPECT_EQ(temporaries(d.path), 0u);
  }
  gw::RunBook again(d.path.string());  // a restarted gateway
  ASSERT_EQ(again.presets().size(), 2u);
  EXPECT_EQ(again.preset("presets/tri-50hz").version(), 2u);
  EXPECT_EQ(again.preset("presets/tri-50hz", 1).description(), "Fig. 10 at 50 Hz");
  EXPECT_EQ(again.delete_preset("presets/tri-50hz"), 2u);
  EXPECT_EQ(error_of([&] { (void)again.preset("presets/tri-50hz"); }), Kind::kNotFound);
  EXPECT_EQ(error_of([&] { again.delete_preset("presets/tri-50hz"); }), Kind::kNotFound);
  EXPECT_FALSE(fs::exists(d.path / "presets" / "tri-50hz"));
  EXPECT_EQ(gw::RunBook(d.path.string()).presets().size(), 1u);
}

TEST(RunBook, BadPresetsAreRefusedNamingTheField) {
  gw::RunBook b("");  // in memory
  std::string why;
  for (const char* bad : {"", "Tri", "-x", "a b", "a/b", "..", "x:y"}) {
    EXPECT_EQ(error_of([&] { b.create_preset(bad, tri(50.0), "op1", 1); }, &why), Kind::kInvalid) << bad;
    EXPECT_NE(why.find("preset_id"), std::string::npos) << why;
  }
  EXPECT_EQ(error_of([&] { b.create_preset(std::string(49, 'a'), tri(50.0), "op1", 1); }), Kind::kInvalid);
  EXPECT_EQ(error_of([&] { b.create_preset("payload-step", tri(50.0), "op1", 1); }, &why), Kind::kInvalid);
  EXPECT_NE(why.find("a built-in preset's name"), std::string::npos) << why;
  EXPECT_EQ(error_of([&] { b.create_preset("x", tri(5000.0), "op1", 1); }, &why), Kind::kInvalid);
  EXPECT_NE(why.find("preset.spec"), std::string::npos) << why;
  EXPECT_NE(why.find("fr_hz"), std::string::npos) << why;
  EXPECT_NE(why.find("5000"), std::string::npos) << why;
  v1::Preset p = tri(50.0);
  p.set_description(std::string("bell\a"));
  EXPECT_EQ(error_of([&] { b.create_preset("x", p, "op1", 1); }, &why), Kind::kInvalid);
  EXPECT_NE(why.find("preset.description: a control character"), std::string::npos) << why;
  p = tri(50.0);
  p.mutable_notes()->add_tags("bad tag");
  EXPECT_EQ(error_of([&] { b.create_preset("x", p, "op1", 1); }, &why), Kind::kInvalid);
  EXPECT_NE(why.find("preset.notes.tags[1] = 'bad tag'"), std::string::npos) << why;
  EXPECT_EQ(error_of([&] { (void)b.preset("tri"); }, &why), Kind::kInvalid);  // not presets/{id}
  EXPECT_EQ(error_of([&] { (void)b.preset("presets/nope"); }, &why), Kind::kNotFound);
  EXPECT_NE(why.find("none kept"), std::string::npos) << why;
  EXPECT_TRUE(b.presets().empty());
}

TEST(RunBook, NotesAreCheckedAndTagsSortedAndUnique) {
  v1::RunNotes n;
  n.set_sample("HOPG #2");
  n.set_notes("line one\n\tline two");
  for (const char* t : {"zeta", "alpha", "zeta", "b.1_x-y"}) n.add_tags(t);
  const v1::RunNotes c = gw::checked_notes(n, "notes");
  ASSERT_EQ(c.tags_size(), 3);
  EXPECT_EQ(c.tags(0), "alpha");
  EXPECT_EQ(c.tags(1), "b.1_x-y");
  EXPECT_EQ(c.tags(2), "zeta");
  std::string why;
  v1::RunNotes bad = n;
  bad.set_sample(std::string(129, 's'));
  EXPECT_EQ(error_of([&] { (void)gw::checked_notes(bad, "notes"); }, &why), Kind::kInvalid);
  EXPECT_NE(why.find("notes.sample: 129 bytes, at most 128"), std::string::npos) << why;
  bad = n;
  bad.set_sample("two\nlines");
  EXPECT_EQ(error_of([&] { (void)gw::checked_notes(bad, "notes"); }), Kind::kInvalid);
  bad = n;
  bad.set_notes(std::string(2049, 'n'));
  EXPECT_EQ(error_of([&] { (void)gw::checked_notes(bad, "notes"); }), Kind::kInvalid);
  bad = n;
  bad.clear_tags();
  for (int i = 0; i < 17; ++i) bad.add_tags("t" + std::to_string(i));
  EXPECT_EQ(error_of([&] { (void)gw::checked_notes(bad, "notes"); }, &why), Kind::kInvalid);
  EXPECT_NE(why.find("17 tags, at most 16"), std::string::npos) << why;
  bad.clear_tags();
  bad.add_tags(std::string(33, 't'));
  EXPECT_EQ(error_of([&] { (void)gw::checked_notes(bad, "notes"); }), Kind::kInvalid);
}

TEST(RunBook, ARunsNotesHaveRevisionsAndTheLoopsSideIsKeptBesideThem) {
  TempDir d;
  const std::uint64_t id = 1766620000123456ULL;  // the loop's run ids: unix microseconds
  {
    gw::RunBook b(d.path.string());
    v1::RunNotes n;
    n.set_sample("P-611 #3");
    n.add_tags("demo");
    const v1::Run r = b.note_start(id, "presets/tri-50hz", 2, n, "op1", 4000);
    EXPECT_EQ(r.notes_edited_unix_ms(), 4000);
    EXPECT_EQ(r.notes().operator_(), "op1");  // by default the token's name
    EXPECT_EQ(r.notes_revision(), 1u);
    EXPECT_EQ(r.started_unix_ms(), 1766620000123);
    EXPECT_EQ(r.preset(), "presets/tri-50hz");
    EXPECT_EQ(r.preset_version(), 2u);
    EXPECT_TRUE(b.sync(live(id, true), 5000));
    EXPECT_FALSE(b.sync(live(id, true), 6000));  // nothing new: nothing written
    EXPECT_TRUE(b.sync(live(id, false, v1::RUN_END_COMPLETED), 7000));
    EXPECT_FALSE(b.sync(live(id, false, v1::RUN_END_COMPLETED), 8000));
    auto kept = b.run(id);
    ASSERT_TRUE(kept);
    EXPECT_EQ(kept->ended_unix_ms(), 7000);  // when its summary was first seen
    EXPECT_EQ(kept->notes().sample(), "P-611 #3");  // the loop's side never touches the notes
    EXPECT_EQ(kept->summary().end(), v1::RUN_END_COMPLETED);
    EXPECT_EQ(kept->notes_edited_unix_ms(), 4000);  // the loop's side leaves the notes' time alone

    v1::UpdateRunNotesRequest u;
    u.mutable_notes()->set_notes("drift after 10 min");
    u.add_update_mask("notes");
    u.add_add_tags("drift");
    u.add_add_tags("demo");
    const v1::Run e = b.update_notes(id, u, "op2", 9000);
    EXPECT_EQ(e.notes_revision(), 2u);
    EXPECT_EQ(e.notes_edited_by(), "op2");
    EXPECT_EQ(e.notes_edited_unix_ms(), 9000);
    EXPECT_EQ(e.notes().notes(), "drift after 10 min");
    EXPECT_EQ(e.notes().sample(), "P-611 #3");  // not in the mask: kept
    ASSERT_EQ(e.notes().tags_size(), 2);
    EXPECT_EQ(e.notes().tags(1), "drift");
    v1::UpdateRunNotesRequest rm;
    rm.add_remove_tags("demo");
    EXPECT_EQ(b.update_notes(id, rm, "op2", 9500).notes().tags_size(), 1);
    v1::UpdateRunNotesRequest bad;
    bad.add_update_mask("colour");
    std::string why;
    EXPECT_EQ(error_of([&] { b.update_notes(id, bad, "op2", 1); }, &why), Kind::kInvalid);
    EXPECT_NE(why.find("update_mask[0] = 'colour'"), std::string::npos) << why;
    EXPECT_EQ(error_of([&] { b.update_notes(id + 1, rm, "op2", 1); }), Kind::kNotFound);
    // A run the book did not start (another client's) is kept from the loop's side alone.
    EXPECT_TRUE(b.sync(live(id + 5, false, v1::RUN_END_FAULT), 10000));
    EXPECT_EQ(b.run(id + 5)->notes_revision(), 0u);
    // The end as the link stamped it (the summary's publication) wins over the sync's time.
    v1::Run ended = live(id + 6, false, v1::RUN_END_COMPLETED);
    ended.set_ended_unix_ms(6500);
    EXPECT_TRUE(b.sync(ended, 12000));
    EXPECT_EQ(b.run(id + 6)->ended_unix_ms(), 6500);
  }
  // Written through: a restarted gateway has it all, and a broken file is skipped, not fatal.
  std::ofstream(d.path / "runs" / "17.json") << "{ not json";
  gw::RunBook again(d.path.string());
  ASSERT_EQ(again.run_count(), 3u);
  const auto r = again.run(id);
  ASSERT_TRUE(r);
  EXPECT_EQ(r->notes_revision(), 3u);
  EXPECT_EQ(r->notes().notes(), "drift after 10 min");
  EXPECT_EQ(r->summary().samples(), 80000u);
  std::vector<std::uint64_t> order;
  again.visit(std::numeric_limits<std::uint64_t>::max(), [&](const v1::Run& x) {
    order.push_back(x.run_id());
    return true;
  });
  EXPECT_EQ(order, (std::vector<std::uint64_t>{id + 6, id + 5, id}));  // newest first
  order.clear();
  again.visit(id + 5, [&](const v1::Run& x) {
    order.push_back(x.run_id());
    return true;
  });
  EXPECT_EQ(order, (std::vector<std::uint64_t>{id}));  // below a page token
  EXPECT_EQ(temporaries(d.path), 0u);
}

TEST(RunBook, TheFiltersOfListRuns) {
  v1::Run r = live(1766620000000000ULL, false, v1::RUN_END_COMPLETED);
  r.set_started_unix_ms(1766620000000);
  r.set_preset("presets/tri-50hz");
  r.mutable_notes()->set_sample("HOPG #2");
  r.mutable_notes()->set_operator_("Alice");
  r.mutable_notes()->set_notes("Creep visible after the step");
  r.mutable_notes()->add_tags("creep");
  r.mutable_notes()->add_tags("demo");
  const auto matches = [&](const std::function<void(v1::ListRunsRequest&)>& set) {
    v1::ListRunsRequest q;
    set(q);
    return gw::RunFilter::from(q).matches(r);
  };
  EXPECT_TRUE(matches([](auto&) {}));
  EXPECT_TRUE(matches([](auto& q) { q.set_since_unix_ms(1766620000000); }));
  EXPECT_FALSE(matches([](auto& q) { q.set_since_unix_ms(1766620000001); }));
  EXPECT_TRUE(matches([](auto& q) { q.set_until_unix_ms(1766620000001); }));
  EXPECT_FALSE(matches([](auto& q) { q.set_until_unix_ms(1766620000000); }));
  EXPECT_TRUE(matches([](auto& q) { q.set_preset("presets/tri-50hz"); }));
  EXPECT_FALSE(matches([](auto& q) { q.set_preset("presets/other"); }));
  EXPECT_TRUE(matches([](auto& q) { q.add_tags("demo"); q.add_tags("creep"); }));
  EXPECT_FALSE(matches([](auto& q) { q.add_tags("demo"); q.add_tags("drift"); }));
  EXPECT_TRUE(matches([](auto& q) { q.set_sample("hopg"); }));
  EXPECT_FALSE(matches([](auto& q) { q.set_sample("mica"); }));
  EXPECT_TRUE(matches([](auto& q) { q.set_operator_("alice"); }));
  EXPECT_FALSE(matches([](auto& q) { q.set_operator_("ali"); }));  // the whole name
  EXPECT_TRUE(matches([](auto& q) { q.add_outcome(v1::RUN_END_FAULT); q.add_outcome(v1::RUN_END_COMPLETED); }));
  EXPECT_FALSE(matches([](auto& q) { q.add_outcome(v1::RUN_END_UNSPECIFIED); }));  // active only
  EXPECT_TRUE(matches([](auto& q) { q.set_reference(v1::REFERENCE_TRIANGLE); }));
  EXPECT_FALSE(matches([](auto& q) { q.set_reference(v1::REFERENCE_RASTER); }));
  EXPECT_TRUE(matches([](auto& q) { q.set_text("creep VISIBLE"); }));
  EXPECT_FALSE(matches([](auto& q) { q.set_text("noise"); }));
  std::string why;
  EXPECT_EQ(error_of([] { v1::ListRunsRequest q; q.set_since_unix_ms(5); q.set_until_unix_ms(5); (void)gw::RunFilter::from(q); }, &why),
            Kind::kInvalid);
  EXPECT_NE(why.find("until_unix_ms = 5 is not after since_unix_ms = 5"), std::string::npos) << why;
  EXPECT_EQ(error_of([] { v1::ListRunsRequest q; q.add_tags("a,b"); (void)gw::RunFilter::from(q); }, &why), Kind::kInvalid);
  EXPECT_NE(why.find("tags[0] = 'a,b'"), std::string::npos) << why;
  EXPECT_EQ(error_of([] { v1::ListRunsRequest q; q.set_preset("tri"); (void)gw::RunFilter::from(q); }), Kind::kInvalid);
  EXPECT_EQ(error_of([] { v1::ListRunsRequest q; q.add_outcome(static_cast<v1::RunEnd>(42)); (void)gw::RunFilter::from(q); }, &why), Kind::kInvalid);
  EXPECT_NE(why.find("outcome[0] = 42"), std::string::npos) << why;
}
