// The MCAP container against the specification (https://mcap.dev/spec): record bytes built
// by hand, round trips for every compression, the summary section parsed independently,
// truncation and recovery, corruption, the flush interval, I/O errors.

#include <fcntl.h>
#include <gtest/gtest.h>
#include <sys/resource.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <csignal>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <random>
#include <set>
#include <string>
#include <vector>

#include "mcap/mcap.hpp"

namespace mcap = nanomrac::mcap;
namespace fs = std::filesystem;

namespace {

// --- bytes by hand --------------------------------------------------------------------------

std::string le16(std::uint16_t v) { return {static_cast<char>(v & 0xFF), static_cast<char>(v >> 8)}; }
std::string le32(std::uint32_t v) {
  std::string s;
  for (int i = 0; i < 4; ++i) s.push_back(static_cast<char>((v >> (8 * i)) & 0xFF));
  return s;
}
std::string le64(std::uint64_t v) {
  std::string s;
  for (int i = 0; i < 8; ++i) s.push_back(static_cast<char>((v >> (8 * i)) & 0xFF));
  return s;
}
std::string str(const std::string& s) { return le32(static_cast<std::uint32_t>(s.size())) + s; }
std::string rec(std::uint8_t op, const std::string& content) {
  return std::string(1, static_cast<char>(op)) + le64(content.size()) + content;
}

std::uint16_t rd16(const std::string& b, std::uint64_t at) {
  return static_cast<std::uint16_t>(static_cast<std::uint8_t>(b.at(at)) | (static_cast<std::uint8_t>(b.at(at + 1)) << 8));
}
std::uint32_t rd32(const std::string& b, std::uint64_t at) {
  std::uint32_t v = 0;
  for (int i = 3; i >= 0; --i) v = (v << 8) | static_cast<std::uint8_t>(b.at(at + i));
  return v;
}
std::uint64_t rd64(const std::string& b, std::uint64_t at) {
  std::uint64_t v = 0;
  for (int i = 7; i >= 0; --i) v = (v << 8) | static_cast<std::uint8_t>(b.at(at + i));
  return v;
}
std::uint8_t op_at(const std::string& b, std::uint64_t at) { return static_cast<std::uint8_t>(b.at(at)); }

// --- files ----------------------------------------------------------------------------------

struct TmpDir {
  fs::path path;
  TmpDir() {
    std::string tmpl = (fs::temp_directory_path() / "nanomrac_mcap_XXXXXX").string();
    if (::mkdtemp(tmpl.data()) == nullptr) throw std::runtime_error("mkdtemp failed");
    path = tmpl;
  }
  ~TmpDir() {
    std::error_code ec;
    fs::remove_all(path, ec);
  }
  [[nodiscard]] std::string file(const std::string& name) const { return (path / name).string(); }
};

std::string slurp(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  return {std::istreambuf_iterator<char>(f), std::istreambuf_iterator<char>()};
}
void spit(const std::string& path, const std::string& bytes) {
  std::ofstream f(path, std::ios::binary | std::ios::trunc);
  f.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
}

// --- data -----------------------------------------------------------------------------------

struct Content {
  std::vector<mcap::Schema> schemas;
  std::vector<mcap::Channel> channels;
  std::vector<mcap::Message> messages;
  std::vector<mcap::Metadata> metadata;
  std::vector<mcap::Attachment> attachments;
};

/// Two schemas, three channels (one without a schema), `n` messages of varying sizes
/// (message 10 empty, message 1000 bigger than `big`), metadata and an attachment.
Content make_content(std::size_t n, std::size_t big, unsigned seed = 7) {
  Content c;
  c.schemas.push_back({1, "nanomrac.Sample", "ros2msg", "float64 y\nfloat64 u\n"});
  c.schemas.push_back({2, "nanomrac.Estimate", "jsonschema", std::string("{\"type\":\"object\"}\0x", 20)});
  c.channels.push_back({1, 1, "/plant/sample", "cdr", {{"qos", "reliable"}, {"rate", "10000"}}});
  c.channels.push_back({5, 2, "/estimator/theta", "json", {}});
  c.channels.push_back({9, 0, "/raw", "bytes", {{"note", "no schema"}}});
  std::mt19937 rng(seed);
  const std::uint16_t ids[] = {1, 5, 9};
  std::uint32_t seq[3] = {0, 0, 0};
  std::uint64_t t = 1'000'000'000;
  for (std::size_t i = 0; i < n; ++i) {
    const std::size_t k = rng() % 3;
    mcap::Message m;
    m.channel_id = ids[k];
    m.sequence = seq[k]++;
    t += 100'000 + rng() % 1000;
    // Not monotonic: some messages arrive late.
    m.log_time = (i % 97 == 50) ? t - 5'000'000 : t;
    if (i == 1) m.log_time = t - 50'000'000;     // the earliest is not the first
    if (i + 2 == n) m.log_time = t + 50'000'000;  // nor the latest the last
    m.publish_time = m.log_time - 1000 * (rng() % 50);
    std::size_t size = rng() % 400;
    if (i == 10) size = 0;
    if (i == 1000 && n > 1000) size = big + 12345;
    m.data.resize(size);
    const bool pattern = (rng() % 2) == 0;
    for (std::size_t j = 0; j < size; ++j) {
      m.data[j] = pattern ? static_cast<std::uint8_t>((j * 7 + i) & 0xFF) : static_cast<std::uint8_t>(rng());
    }
    c.messages.push_back(std::move(m));
  }
  c.metadata.push_back({"run", {{"controller", "mrac"}, {"plant", "piezo"}}});
  c.metadata.push_back({"empty", {}});
  std::string blob(3000, '\0');
  for (std::size_t j = 0; j < blob.size(); ++j) blob[j] = static_cast<char>(rng());
  c.attachments.push_back({123, 456, "config.yaml", "application/yaml", blob});
  return c;
}

/// Writes schemas, channels, the first half of the messages, the metadata, the rest of the
/// messages, the attachment; returns the writer's statistics.
mcap::Statistics write_content(const std::string& path, const Content& c, mcap::WriterOptions o) {
  mcap::Writer w(path, o);
  for (const auto& s : c.schemas) w.add_schema(s);
  for (const auto& ch : c.channels) w.add_channel(ch);
  const std::size_t half = c.messages.size() / 2;
  for (std::size_t i = 0; i < half; ++i) w.write(c.messages[i]);
  for (const auto& m : c.metadata) w.write_metadata(m);
  for (std::size_t i = half; i < c.messages.size(); ++i) w.write(c.messages[i]);
  for (const auto& a : c.attachments) w.write_attachment(a);
  w.close();
  EXPECT_FALSE(w.is_open());
  EXPECT_EQ(w.bytes_written(), fs::file_size(path));
  return w.statistics();
}

std::vector<mcap::Message> read_messages(const mcap::Reader& r) {
  std::vector<mcap::Message> out;
  r.for_each_message([&](const mcap::MessageView& v) {
    mcap::Message m;
    m.channel_id = v.channel_id;
    m.sequence = v.sequence;
    m.log_time = v.log_time;
    m.publish_time = v.publish_time;
    m.data.assign(v.data, v.data + v.size);
    out.push_back(std::move(m));
    return true;
  });
  return out;
}

void expect_messages(const std::vector<mcap::Message>& got, const std::vector<mcap::Message>& want,
                     std::size_t count, const std::string& where) {
  ASSERT_EQ(got.size(), count) << where;
  ASSERT_LE(count, want.size()) << where;
  for (std::size_t i = 0; i < count; ++i) {
    ASSERT_EQ(got[i].channel_id, want[i].channel_id) << where << " message " << i;
    ASSERT_EQ(got[i].sequence, want[i].sequence) << where << " message " << i;
    ASSERT_EQ(got[i].log_time, want[i].log_time) << where << " message " << i;
    ASSERT_EQ(got[i].publish_time, want[i].publish_time) << where << " message " << i;
    ASSERT_EQ(got[i].data, want[i].data) << where << " message " << i;
  }
}

void expect_same_statistics(const mcap::Statistics& a, const mcap::Statistics& b) {
  EXPECT_EQ(a.message_count, b.message_count);
  EXPECT_EQ(a.schema_count, b.schema_count);
  EXPECT_EQ(a.channel_count, b.channel_count);
  EXPECT_EQ(a.attachment_count, b.attachment_count);
  EXPECT_EQ(a.metadata_count, b.metadata_count);
  EXPECT_EQ(a.chunk_count, b.chunk_count);
  EXPECT_EQ(a.message_start_time, b.message_start_time);
  EXPECT_EQ(a.message_end_time, b.message_end_time);
  EXPECT_EQ(a.channel_message_counts, b.channel_message_counts);
}

void expect_same_content(const mcap::Scan& s, const Content& c) {
  ASSERT_EQ(s.schemas.size(), c.schemas.size());
  for (const auto& want : c.schemas) {
    ASSERT_EQ(s.schemas.count(want.id), 1U) << "schema " << want.id;
    const auto& got = s.schemas.at(want.id);
    EXPECT_EQ(got.id, want.id);
    EXPECT_EQ(got.name, want.name);
    EXPECT_EQ(got.encoding, want.encoding);
    EXPECT_EQ(got.data, want.data);
  }
  ASSERT_EQ(s.channels.size(), c.channels.size());
  for (const auto& want : c.channels) {
    ASSERT_EQ(s.channels.count(want.id), 1U) << "channel " << want.id;
    const auto& got = s.channels.at(want.id);
    EXPECT_EQ(got.id, want.id);
    EXPECT_EQ(got.schema_id, want.schema_id);
    EXPECT_EQ(got.topic, want.topic);
    EXPECT_EQ(got.message_encoding, want.message_encoding);
    EXPECT_EQ(got.metadata, want.metadata);
  }
  ASSERT_EQ(s.metadata.size(), c.metadata.size());
  for (std::size_t i = 0; i < c.metadata.size(); ++i) {
    EXPECT_EQ(s.metadata[i].name, c.metadata[i].name);
    EXPECT_EQ(s.metadata[i].entries, c.metadata[i].entries);
  }
  ASSERT_EQ(s.attachments.size(), c.attachments.size());
  for (std::size_t i = 0; i < c.attachments.size(); ++i) {
    EXPECT_EQ(s.attachments[i].log_time, c.attachments[i].log_time);
    EXPECT_EQ(s.attachments[i].create_time, c.attachments[i].create_time);
    EXPECT_EQ(s.attachments[i].name, c.attachments[i].name);
    EXPECT_EQ(s.attachments[i].media_type, c.attachments[i].media_type);
    EXPECT_EQ(s.attachments[i].data, c.attachments[i].data);
  }
}

std::string join(const std::vector<std::string>& v) {
  std::string s;
  for (const auto& x : v) s += x + "\n";
  return s;
}

bool mentions(const std::vector<std::string>& problems, const std::string& what) {
  for (const auto& p : problems) {
    if (p.find(what) != std::string::npos) return true;
  }
  return false;
}

mcap::WriterOptions fast_options(mcap::Compression c, std::size_t chunk_size) {
  mcap::WriterOptions o;
  o.compression = c;
  o.chunk_size = chunk_size;
  o.sync = false;
  return o;
}

}  // namespace

// --- 1. CRC ---------------------------------------------------------------------------------

TEST(Mcap, Crc32KnownValuesAndIncremental) {
  EXPECT_EQ(mcap::crc32(0, "123456789", 9), 0xCBF43926U);
  EXPECT_EQ(mcap::crc32(0, "The quick brown fox jumps over the lazy dog", 43), 0x414FA339U);
  EXPECT_EQ(mcap::crc32(0, "", 0), 0U);
  EXPECT_EQ(mcap::crc32(0, "a", 1), 0xE8B7BE43U);

  std::mt19937 rng(1);
  std::string data(10007, '\0');
  for (auto& ch : data) ch = static_cast<char>(rng());
  const std::uint32_t whole = mcap::crc32(0, data.data(), data.size());
  for (std::size_t cut : {std::size_t{0}, std::size_t{1}, std::size_t{3}, std::size_t{8}, std::size_t{9},
                          std::size_t{4096}, std::size_t{10006}, data.size()}) {
    const std::uint32_t part = mcap::crc32(0, data.data(), cut);
    EXPECT_EQ(mcap::crc32(part, data.data() + cut, data.size() - cut), whole) << "cut " << cut;
  }
  // Byte by byte.
  std::uint32_t c = 0;
  for (char ch : data) c = mcap::crc32(c, &ch, 1);
  EXPECT_EQ(c, whole);
}

// --- 2. record bytes ------------------------------------------------------------------------

TEST(Mcap, RecordBytesMatchTheSpecification) {
  // Header, fully literal.
  EXPECT_EQ(mcap::records::header({"", "nanomrac"}),
            std::string("\x01\x10\x00\x00\x00\x00\x00\x00\x00"
                        "\x00\x00\x00\x00"
                        "\x08\x00\x00\x00"
                        "nanomrac",
                        9 + 16));
  EXPECT_EQ(mcap::records::header({"ros2", "lib"}), rec(0x01, str("ros2") + str("lib")));

  EXPECT_EQ(mcap::records::schema({1, "pos", "jsonschema", "{}"}),
            rec(0x03, le16(1) + str("pos") + str("jsonschema") + le32(2) + "{}"));

  EXPECT_EQ(mcap::records::channel({2, 1, "/plant/y", "cdr", {{"k", "v"}}}),
            rec(0x04, le16(2) + le16(1) + str("/plant/y") + str("cdr") + le32(10) + str("k") + str("v")));
  // Two entries: written in key order whatever the insertion order.
  EXPECT_EQ(mcap::records::channel({3, 0, "t", "e", {{"b", "2"}, {"a", "1"}}}),
            rec(0x04, le16(3) + le16(0) + str("t") + str("e") + le32(20) + str("a") + str("1") + str("b") + str("2")));

  const std::uint8_t payload[] = {'a', 'b', 'c'};
  mcap::MessageView mv{2, 7, 100, 90, payload, 3};
  EXPECT_EQ(mcap::records::message(mv), rec(0x05, le16(2) + le32(7) + le64(100) + le64(90) + "abc"));
  mcap::MessageView empty{0xBEEF, 0xFFFFFFFFU, 0x0102030405060708ULL, 1, nullptr, 0};
  EXPECT_EQ(mcap::records::message(empty),
            rec(0x05, le16(0xBEEF) + le32(0xFFFFFFFFU) + le64(0x0102030405060708ULL) + le64(1)));

  const std::string att_fields = le64(5) + le64(6) + str("a.txt") + str("text/plain") + le64(5) + "hello";
  // The CRC of these 52 bytes, computed independently (zlib.crc32).
  EXPECT_EQ(mcap::crc32(0, att_fields.data(), att_fields.size()), 0x0983AC5AU);
  EXPECT_EQ(mcap::records::attachment({5, 6, "a.txt", "text/plain", "hello"}), rec(0x09, att_fields + le32(0x0983AC5AU)));

  EXPECT_EQ(mcap::records::metadata({"run", {{"b", "2"}, {"a", "1"}}}),
            rec(0x0C, str("run") + le32(20) + str("a") + str("1") + str("b") + str("2")));
  EXPECT_EQ(mcap::records::metadata({"none", {}}), rec(0x0C, str("none") + le32(0)));

  mcap::Statistics st;
  st.message_count = 15;
  st.schema_count = 2;
  st.channel_count = 3;
  st.attachment_count = 1;
  st.metadata_count = 1;
  st.chunk_count = 4;
  st.message_start_time = 100;
  st.message_end_time = 200;
  st.channel_message_counts = {{3, 5}, {1, 10}};
  EXPECT_EQ(mcap::records::statistics(st),
            rec(0x0B, le64(15) + le16(2) + le32(3) + le32(1) + le32(1) + le32(4) + le64(100) + le64(200) + le32(20) +
                          le16(1) + le64(10) + le16(3) + le64(5)));

  EXPECT_EQ(mcap::records::data_end(0x12345678U), std::string("\x0F\x04\0\0\0\0\0\0\0\x78\x56\x34\x12", 13));
  EXPECT_EQ(mcap::records::footer(10, 20, 0xDEADBEEFU), rec(0x02, le64(10) + le64(20) + le32(0xDEADBEEFU)));
  EXPECT_EQ(mcap::records::footer(0, 0, 0).size(), 29U);
  EXPECT_EQ(mcap::kMagic, std::string_view("\x89MCAP0\r\n", 8));
}

TEST(Mcap, CompressionNames) {
  EXPECT_EQ(mcap::parse_compression("none"), mcap::Compression::none);
  EXPECT_EQ(mcap::parse_compression("zstd"), mcap::Compression::zstd);
  EXPECT_EQ(mcap::parse_compression("lz4"), mcap::Compression::lz4);
  for (auto c : {mcap::Compression::none, mcap::Compression::zstd, mcap::Compression::lz4}) {
    EXPECT_EQ(mcap::parse_compression(mcap::to_string(c)), c);
  }
  EXPECT_EQ(mcap::spec_name(mcap::Compression::none), "");
  EXPECT_EQ(mcap::spec_name(mcap::Compression::zstd), "zstd");
  EXPECT_EQ(mcap::spec_name(mcap::Compression::lz4), "lz4");
  try {
    (void)mcap::parse_compression("gzip");
    FAIL() << "gzip accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("gzip"), std::string::npos) << e.what();
  }
}

// --- 3. round trips -------------------------------------------------------------------------

namespace {

void round_trip(mcap::Compression comp, const std::string& spec) {
  TmpDir dir;
  const std::string path = dir.file("rt.mcap");
  constexpr std::size_t kChunk = 16 * 1024;
  const Content c = make_content(3000, kChunk);
  ASSERT_TRUE(c.messages[10].data.empty());
  ASSERT_GT(c.messages[1000].data.size(), kChunk);

  mcap::WriterOptions o = fast_options(comp, kChunk);
  o.profile = "nanomrac-test";
  const mcap::Statistics ws = write_content(path, c, o);

  mcap::Reader r(path);
  const mcap::Scan& s = r.scan();
  EXPECT_TRUE(s.has_summary);
  EXPECT_TRUE(s.problems.empty()) << join(s.problems);
  EXPECT_EQ(s.header.profile, "nanomrac-test");
  EXPECT_EQ(s.header.library, "nanomrac");
  EXPECT_EQ(s.file_size, fs::file_size(path));
  expect_same_content(s, c);
  expect_messages(read_messages(r), c.messages, c.messages.size(), "round trip");

  // Statistics: the writer's, the scan's and the test's own count agree.
  expect_same_statistics(s.statistics, ws);
  EXPECT_EQ(ws.message_count, 3000U);
  EXPECT_EQ(ws.schema_count, 2U);
  EXPECT_EQ(ws.channel_count, 3U);
  EXPECT_EQ(ws.attachment_count, 1U);
  EXPECT_EQ(ws.metadata_count, 2U);
  std::map<std::uint16_t, std::uint64_t> counts;
  std::uint64_t lo = UINT64_MAX;
  std::uint64_t hi = 0;
  std::size_t total_records = 0;
  for (const auto& m : c.messages) {
    ++counts[m.channel_id];
    lo = std::min(lo, m.log_time);
    hi = std::max(hi, m.log_time);
    total_records += 9 + 22 + m.data.size();
  }
  EXPECT_EQ(ws.channel_message_counts, counts);
  EXPECT_EQ(ws.message_start_time, lo);
  EXPECT_EQ(ws.message_end_time, hi);

  ASSERT_GE(s.chunks.size(), 5U);
  EXPECT_EQ(ws.chunk_count, s.chunks.size());
  std::uint64_t in_chunks = 0;
  std::uint64_t uncompressed = 0;
  for (const auto& ch : s.chunks) {
    EXPECT_EQ(ch.compression, spec);
    in_chunks += ch.message_count;
    uncompressed += ch.uncompressed_size;
    EXPECT_LE(ch.message_start_time, ch.message_end_time);
    if (comp == mcap::Compression::none) {
      EXPECT_EQ(ch.compressed_size, ch.uncompressed_size);
    }
  }
  EXPECT_EQ(in_chunks, 3000U);
  EXPECT_EQ(uncompressed, total_records);  // chunks hold exactly the Message records

  // Stopping early.
  std::size_t seen = 0;
  r.for_each_message([&](const mcap::MessageView&) { return ++seen < 5; });
  EXPECT_EQ(seen, 5U);
}

}  // namespace

TEST(Mcap, RoundTripNone) { round_trip(mcap::Compression::none, ""); }
TEST(Mcap, RoundTripZstd) { round_trip(mcap::Compression::zstd, "zstd"); }
TEST(Mcap, RoundTripLz4) { round_trip(mcap::Compression::lz4, "lz4"); }

TEST(Mcap, DestructorClosesTheFile) {
  TmpDir dir;
  const std::string path = dir.file("d.mcap");
  {
    mcap::Writer w(path, fast_options(mcap::Compression::zstd, 1024));
    w.add_schema({1, "s", "e", ""});
    w.add_channel({3, 1, "/t", "cdr", {}});
    mcap::Message m{3, 0, 10, 10, {1, 2, 3}};
    w.write(m);
    w.close();
    w.close();  // idempotent
    EXPECT_THROW(w.write(m), mcap::Error);
  }
  {
    mcap::Writer w(path, fast_options(mcap::Compression::lz4, 1024));
    w.add_channel({3, 0, "/t", "cdr", {}});
    w.write(mcap::Message{3, 0, 10, 10, {1, 2, 3}});
  }  // no close(): the destructor writes the summary
  mcap::Reader r(path);
  EXPECT_TRUE(r.scan().has_summary);
  EXPECT_TRUE(r.scan().problems.empty()) << join(r.scan().problems);
  EXPECT_EQ(r.scan().statistics.message_count, 1U);
  EXPECT_EQ(read_messages(r).size(), 1U);
}

// --- 4. the summary section, parsed independently ---------------------------------------------

TEST(Mcap, SummarySectionPointsToTheRecords) {
  TmpDir dir;
  const std::string path = dir.file("s.mcap");
  Content c = make_content(1500, 4096);
  c.attachments.push_back({7, 8, "second.bin", "application/octet-stream", "xyz"});
  // Uncompressed chunks so that the test can follow message index offsets itself.
  const mcap::Statistics ws = write_content(path, c, fast_options(mcap::Compression::none, 4096));
  const std::string f = slurp(path);
  const std::uint64_t n = f.size();

  ASSERT_GT(n, 8U + 29U + 8U);
  ASSERT_EQ(f.substr(0, 8), std::string(mcap::kMagic));
  ASSERT_EQ(f.substr(n - 8), std::string(mcap::kMagic));
  const std::uint64_t fpos = n - 8 - 29;
  ASSERT_EQ(op_at(f, fpos), 0x02);
  ASSERT_EQ(rd64(f, fpos + 1), 20U);
  const std::uint64_t summary_start = rd64(f, fpos + 9);
  const std::uint64_t summary_offset_start = rd64(f, fpos + 17);
  const std::uint32_t summary_crc = rd32(f, fpos + 25);
  ASSERT_GT(summary_start, 0U);
  ASSERT_GE(summary_offset_start, summary_start);
  ASSERT_LE(summary_offset_start, fpos);
  EXPECT_EQ(summary_crc, mcap::crc32(0, f.data() + summary_start, fpos + 25 - summary_start));

  // Data End just before the summary, with the CRC of everything before it.
  const std::uint64_t de = summary_start - 13;
  ASSERT_EQ(op_at(f, de), 0x0F);
  ASSERT_EQ(rd64(f, de + 1), 4U);
  EXPECT_EQ(rd32(f, de + 9), mcap::crc32(0, f.data(), de));

  // The data section: records tile [8, de); Header first; schemas and channels outside chunks.
  std::map<std::uint64_t, std::uint8_t> data_records;  // offset -> opcode
  {
    std::uint64_t p = 8;
    while (p < de) {
      data_records[p] = op_at(f, p);
      p += 9 + rd64(f, p + 1);
    }
    ASSERT_EQ(p, de);
    ASSERT_EQ(data_records.begin()->second, 0x01);
    std::size_t schemas = 0;
    std::size_t channels = 0;
    std::size_t chunks = 0;
    for (const auto& [off, op] : data_records) {
      if (op == 0x03) ++schemas;
      if (op == 0x04) ++channels;
      if (op == 0x06) ++chunks;
    }
    EXPECT_EQ(schemas, 2U);
    EXPECT_EQ(channels, 3U);
    EXPECT_EQ(chunks, ws.chunk_count);
  }

  // The summary records and the summary offset records.
  std::vector<std::pair<std::uint64_t, std::uint8_t>> summary;  // offset, opcode
  std::uint64_t p = summary_start;
  while (p < summary_offset_start) {
    summary.emplace_back(p, op_at(f, p));
    p += 9 + rd64(f, p + 1);
  }
  ASSERT_EQ(p, summary_offset_start);
  std::set<std::uint8_t> summary_ops;
  for (const auto& [off, op] : summary) summary_ops.insert(op);
  EXPECT_EQ(summary_ops, (std::set<std::uint8_t>{0x03, 0x04, 0x0B, 0x08, 0x0A, 0x0D}));

  std::uint64_t covered_until = summary_start;
  std::set<std::uint8_t> group_ops;
  while (p < fpos) {
    ASSERT_EQ(op_at(f, p), 0x0E);
    ASSERT_EQ(rd64(f, p + 1), 17U);
    const std::uint8_t group = op_at(f, p + 9);
    const std::uint64_t start = rd64(f, p + 10);
    const std::uint64_t length = rd64(f, p + 18);
    EXPECT_EQ(start, covered_until) << "groups are contiguous";
    group_ops.insert(group);
    std::uint64_t q = start;
    while (q < start + length) {
      EXPECT_EQ(op_at(f, q), group) << "record at " << q;
      q += 9 + rd64(f, q + 1);
    }
    EXPECT_EQ(q, start + length);
    covered_until = start + length;
    p += 9 + 17;
  }
  ASSERT_EQ(p, fpos);
  EXPECT_EQ(covered_until, summary_offset_start);
  EXPECT_EQ(group_ops, summary_ops);

  std::size_t chunk_indexes = 0;
  std::size_t attachment_indexes = 0;
  std::size_t metadata_indexes = 0;
  std::uint64_t indexed_messages = 0;
  for (const auto& [off, op] : summary) {
    std::uint64_t q = off + 9;
    if (op == 0x0B) {  // Statistics
      EXPECT_EQ(rd64(f, q), ws.message_count);
      EXPECT_EQ(rd16(f, q + 8), ws.schema_count);
      EXPECT_EQ(rd32(f, q + 10), ws.channel_count);
      EXPECT_EQ(rd32(f, q + 14), ws.attachment_count);
      EXPECT_EQ(rd32(f, q + 18), ws.metadata_count);
      EXPECT_EQ(rd32(f, q + 22), ws.chunk_count);
    } else if (op == 0x08) {  // Chunk Index
      ++chunk_indexes;
      const std::uint64_t t0 = rd64(f, q);
      const std::uint64_t t1 = rd64(f, q + 8);
      const std::uint64_t chunk_off = rd64(f, q + 16);
      const std::uint64_t chunk_len = rd64(f, q + 24);
      q += 32;
      const std::uint32_t map_len = rd32(f, q);
      q += 4;
      std::map<std::uint16_t, std::uint64_t> mi;
      for (std::uint64_t e = q; e < q + map_len; e += 10) mi[rd16(f, e)] = rd64(f, e + 2);
      q += map_len;
      const std::uint64_t mi_len = rd64(f, q);
      q += 8;
      const std::uint32_t comp_len = rd32(f, q);
      EXPECT_EQ(f.substr(q + 4, comp_len), "");
      q += 4 + comp_len;
      const std::uint64_t compressed = rd64(f, q);
      const std::uint64_t uncompressed = rd64(f, q + 8);

      ASSERT_EQ(data_records.count(chunk_off), 1U) << "chunk index points to a record";
      ASSERT_EQ(op_at(f, chunk_off), 0x06);
      EXPECT_EQ(9 + rd64(f, chunk_off + 1), chunk_len);
      EXPECT_EQ(rd64(f, chunk_off + 9), t0);
      EXPECT_EQ(rd64(f, chunk_off + 17), t1);
      EXPECT_EQ(rd64(f, chunk_off + 25), uncompressed);
      const std::uint32_t ucrc = rd32(f, chunk_off + 33);
      EXPECT_EQ(rd32(f, chunk_off + 37), 0U);  // compression ""
      EXPECT_EQ(rd64(f, chunk_off + 41), compressed);
      const std::string records = f.substr(chunk_off + 49, compressed);
      EXPECT_EQ(records.size(), uncompressed);
      EXPECT_EQ(mcap::crc32(0, records.data(), records.size()), ucrc);

      // Message indexes follow the chunk, one per channel in it.
      std::set<std::uint16_t> channels_in_chunk;
      for (std::uint64_t r = 0; r < records.size(); r += 9 + rd64(records, r + 1)) {
        ASSERT_EQ(op_at(records, r), 0x05);
        channels_in_chunk.insert(rd16(records, r + 9));
      }
      std::set<std::uint16_t> indexed;
      std::uint64_t mi_total = 0;
      for (const auto& [ch, mi_off] : mi) {
        indexed.insert(ch);
        ASSERT_EQ(data_records.count(mi_off), 1U);
        ASSERT_EQ(op_at(f, mi_off), 0x07);
        EXPECT_GE(mi_off, chunk_off + chunk_len);
        EXPECT_LT(mi_off, chunk_off + chunk_len + mi_len);
        EXPECT_EQ(rd16(f, mi_off + 9), ch);
        const std::uint32_t arr = rd32(f, mi_off + 11);
        EXPECT_EQ(rd64(f, mi_off + 1), 2U + 4U + arr);
        mi_total += 9 + rd64(f, mi_off + 1);
        for (std::uint64_t e = mi_off + 15; e < mi_off + 15 + arr; e += 16) {
          const std::uint64_t t = rd64(f, e);
          const std::uint64_t o = rd64(f, e + 8);
          ASSERT_LT(o, records.size());
          EXPECT_EQ(op_at(records, o), 0x05);
          EXPECT_EQ(rd16(records, o + 9), ch);
          EXPECT_EQ(rd64(records, o + 15), t);
          EXPECT_GE(t, t0);
          EXPECT_LE(t, t1);
          ++indexed_messages;
        }
      }
      EXPECT_EQ(indexed, channels_in_chunk);
      EXPECT_EQ(mi_total, mi_len);
    } else if (op == 0x0A) {  // Attachment Index
      const std::uint64_t a_off = rd64(f, q);
      const std::uint64_t a_len = rd64(f, q + 8);
      const std::uint64_t log_time = rd64(f, q + 16);
      const std::uint64_t create_time = rd64(f, q + 24);
      const std::uint64_t data_size = rd64(f, q + 32);
      const std::uint32_t name_len = rd32(f, q + 40);
      const std::string name = f.substr(q + 44, name_len);
      const auto& want = c.attachments.at(attachment_indexes++);
      EXPECT_EQ(name, want.name);
      EXPECT_EQ(log_time, want.log_time);
      EXPECT_EQ(create_time, want.create_time);
      EXPECT_EQ(data_size, want.data.size());
      ASSERT_EQ(data_records.count(a_off), 1U);
      ASSERT_EQ(op_at(f, a_off), 0x09);
      EXPECT_EQ(9 + rd64(f, a_off + 1), a_len);
      EXPECT_EQ(f.substr(a_off, a_len), mcap::records::attachment(want));
    } else if (op == 0x0D) {  // Metadata Index
      const std::uint64_t m_off = rd64(f, q);
      const std::uint64_t m_len = rd64(f, q + 8);
      const std::uint32_t name_len = rd32(f, q + 16);
      const auto& want = c.metadata.at(metadata_indexes++);
      EXPECT_EQ(f.substr(q + 20, name_len), want.name);
      ASSERT_EQ(data_records.count(m_off), 1U);
      ASSERT_EQ(op_at(f, m_off), 0x0C);
      EXPECT_EQ(f.substr(m_off, m_len), mcap::records::metadata(want));
    }
  }
  EXPECT_EQ(chunk_indexes, ws.chunk_count);
  EXPECT_EQ(attachment_indexes, 2U);
  EXPECT_EQ(metadata_indexes, 2U);
  EXPECT_EQ(indexed_messages, 1500U);

  mcap::Reader r(path);
  EXPECT_TRUE(r.scan().has_summary);
  EXPECT_TRUE(r.scan().problems.empty()) << join(r.scan().problems);
}

// --- 5. truncation and recovery ---------------------------------------------------------------

TEST(Mcap, TruncatedFilesReadUpToTheLastCompleteChunk) {
  TmpDir dir;
  const std::string full = dir.file("full.mcap");
  Content c = make_content(120, 0);
  c.metadata.clear();
  c.attachments.clear();
  write_content(full, c, fast_options(mcap::Compression::zstd, 2048));
  const std::string f = slurp(full);

  std::vector<mcap::ChunkInfo> chunks;
  {
    mcap::Reader r(full);
    ASSERT_TRUE(r.scan().has_summary);
    chunks = r.scan().chunks;
  }
  ASSERT_GE(chunks.size(), 5U);
  const std::uint64_t summary_start = rd64(f, f.size() - 8 - 29 + 9);
  const std::uint64_t data_end = summary_start - 13;
  const std::uint64_t header_end = 8 + 9 + rd64(f, 9);
  const std::uint64_t first_chunk = chunks.front().offset;

  struct Cut {
    std::uint64_t at;
    std::size_t chunks_complete;
    bool boundary;
    std::string what;
  };
  std::vector<Cut> cuts;
  for (std::size_t k = 0; k < chunks.size(); ++k) {
    const auto& ch = chunks[k];
    const std::uint64_t chunk_end = ch.offset + ch.length;
    const std::uint64_t mi_end = k + 1 < chunks.size() ? chunks[k + 1].offset : data_end;
    ASSERT_EQ(op_at(f, chunk_end), 0x07);
    cuts.push_back({ch.offset, k, true, "at chunk " + std::to_string(k)});
    cuts.push_back({ch.offset + 5, k, false, "in the opcode/length of chunk " + std::to_string(k)});
    cuts.push_back({ch.offset + ch.length / 2, k, false, "in the middle of chunk " + std::to_string(k)});
    cuts.push_back({chunk_end - 1, k, false, "one byte short of chunk end " + std::to_string(k)});
    cuts.push_back({chunk_end, k + 1, true, "at the end of chunk " + std::to_string(k)});
    cuts.push_back({chunk_end + 12, k + 1, false, "in the message index after chunk " + std::to_string(k)});
    cuts.push_back({mi_end, k + 1, true, "after the message indexes of chunk " + std::to_string(k)});
  }
  cuts.push_back({header_end, 0, true, "right after the header"});
  cuts.push_back({header_end + 3, 0, false, "in the first schema"});
  cuts.push_back({first_chunk - 1, 0, false, "in the last channel"});
  cuts.push_back({data_end + 6, chunks.size(), false, "in Data End"});
  cuts.push_back({summary_start, chunks.size(), true, "after Data End"});
  cuts.push_back({summary_start + 40, chunks.size(), false, "in the summary"});
  cuts.push_back({f.size() - 1, chunks.size(), false, "in the closing magic"});
  cuts.push_back({f.size() - 8, chunks.size(), false, "before the closing magic"});

  const std::string cut_path = dir.file("cut.mcap");
  const std::string fixed_path = dir.file("fixed.mcap");
  for (const Cut& cut : cuts) {
    SCOPED_TRACE(cut.what + " (offset " + std::to_string(cut.at) + ")");
    spit(cut_path, f.substr(0, cut.at));
    std::size_t expected = 0;
    for (std::size_t k = 0; k < cut.chunks_complete; ++k) expected += chunks[k].message_count;
    {
      mcap::Reader r(cut_path);
      const mcap::Scan& s = r.scan();
      EXPECT_FALSE(s.has_summary);
      EXPECT_EQ(s.file_size, cut.at);
      EXPECT_LE(s.valid_end, cut.at);
      if (!cut.boundary) {
        EXPECT_FALSE(s.problems.empty());
      }
      EXPECT_EQ(s.chunks.size(), cut.chunks_complete);
      EXPECT_EQ(s.statistics.message_count, expected);
      EXPECT_EQ(s.channels.size(), cut.at >= first_chunk ? 3U : s.channels.size());
      expect_messages(read_messages(r), c.messages, expected, cut.what);
    }
    const mcap::Scan in = mcap::recover(cut_path, fixed_path, fast_options(mcap::Compression::lz4, 4096));
    EXPECT_EQ(in.statistics.message_count, expected);
    mcap::Reader fixed(fixed_path);
    EXPECT_TRUE(fixed.scan().has_summary);
    EXPECT_TRUE(fixed.scan().problems.empty()) << join(fixed.scan().problems);
    expect_messages(read_messages(fixed), c.messages, expected, cut.what + " recovered");
  }

  // Inside the magic or the Header: not an MCAP file.
  for (std::uint64_t at : {std::uint64_t{0}, std::uint64_t{4}, std::uint64_t{8}, std::uint64_t{12},
                           std::uint64_t{17}, header_end - 1}) {
    spit(cut_path, f.substr(0, at));
    EXPECT_THROW(mcap::Reader r(cut_path), mcap::Error) << "cut at " << at;
  }

  // Recovery in place.
  spit(cut_path, f.substr(0, chunks[2].offset + chunks[2].length / 2));
  const mcap::Scan in = mcap::recover(cut_path, cut_path, fast_options(mcap::Compression::none, 1 << 20));
  EXPECT_FALSE(in.has_summary);
  EXPECT_FALSE(fs::exists(cut_path + ".recover.tmp"));
  mcap::Reader r(cut_path);
  EXPECT_TRUE(r.scan().has_summary);
  expect_messages(read_messages(r), c.messages, chunks[0].message_count + chunks[1].message_count, "in place");
}

// --- 6. corruption --------------------------------------------------------------------------

TEST(Mcap, CorruptChunkIsSkippedAndCorruptAttachmentReported) {
  for (auto comp : {mcap::Compression::none, mcap::Compression::zstd, mcap::Compression::lz4}) {
    SCOPED_TRACE(mcap::to_string(comp));
    TmpDir dir;
    const std::string path = dir.file("c.mcap");
    Content c = make_content(600, 0);
    write_content(path, c, fast_options(comp, 2048));
    std::vector<mcap::ChunkInfo> chunks;
    std::uint64_t attachment_offset = 0;
    {
      mcap::Reader r(path);
      chunks = r.scan().chunks;
    }
    ASSERT_GE(chunks.size(), 5U);
    const std::string f = slurp(path);
    {
      // The attachment is the last record before Data End.
      std::uint64_t p = 8;
      while (op_at(f, p) != 0x0F) {
        if (op_at(f, p) == 0x09) attachment_offset = p;
        p += 9 + rd64(f, p + 1);
      }
      ASSERT_GT(attachment_offset, 0U);
    }

    // A byte in the middle of chunk 2's records.
    const auto& bad = chunks[2];
    std::string g = f;
    const std::uint64_t records_at = bad.offset + bad.length - bad.compressed_size;
    g[records_at + bad.compressed_size / 2] ^= 0x5A;
    spit(path, g);
    {
      mcap::Reader r(path);
      const mcap::Scan& s = r.scan();
      EXPECT_TRUE(mentions(s.problems, "Chunk at offset " + std::to_string(bad.offset))) << join(s.problems);
      EXPECT_TRUE(mentions(s.problems, "data section CRC")) << join(s.problems);
      ASSERT_EQ(s.chunks.size(), chunks.size() - 1);
      for (const auto& ch : s.chunks) EXPECT_NE(ch.offset, bad.offset);
      std::vector<mcap::Message> want;
      std::size_t i = 0;
      for (std::size_t k = 0; k < chunks.size(); ++k) {
        for (std::uint64_t j = 0; j < chunks[k].message_count; ++j, ++i) {
          if (k != 2) want.push_back(c.messages[i]);
        }
      }
      EXPECT_EQ(s.statistics.message_count, want.size());
      expect_messages(read_messages(r), want, want.size(), "corrupt chunk");
      EXPECT_EQ(s.attachments.size(), 1U);
    }

    // A byte of the attachment's data.
    g = f;
    g[attachment_offset + 9 + 8 + 8 + 4 + 11 + 4 + 16 + 8 + 100] ^= 0x01;
    spit(path, g);
    {
      mcap::Reader r(path);
      const mcap::Scan& s = r.scan();
      EXPECT_TRUE(mentions(s.problems, "Attachment 'config.yaml'")) << join(s.problems);
      EXPECT_TRUE(mentions(s.problems, "CRC mismatch")) << join(s.problems);
      EXPECT_TRUE(s.attachments.empty());
      EXPECT_EQ(s.chunks.size(), chunks.size());
      expect_messages(read_messages(r), c.messages, c.messages.size(), "corrupt attachment");
    }
  }
}

// --- 7. flush interval ----------------------------------------------------------------------

TEST(Mcap, FlushIntervalPutsMessagesOnDiskBeforeClose) {
  TmpDir dir;
  const std::string path = dir.file("f.mcap");
  mcap::WriterOptions o;
  o.compression = mcap::Compression::zstd;
  o.chunk_size = std::size_t{1} << 30;
  o.flush_interval = std::chrono::milliseconds(50);
  o.sync = true;
  mcap::Writer w(path, o);
  w.add_schema({1, "s", "e", "x"});
  w.add_channel({4, 1, "/y", "cdr", {}});
  const Content c = make_content(200, 0);
  std::vector<mcap::Message> msgs;
  for (const auto& m : c.messages) {
    mcap::Message x = m;
    x.channel_id = 4;
    msgs.push_back(std::move(x));
  }
  const auto before = std::chrono::steady_clock::now();
  for (std::size_t i = 0; i < 100; ++i) w.write(msgs[i]);
  // Not yet due: whatever time the first message was buffered, it is later than `before`.
  w.flush_if_due(before);
  w.flush_if_due(before + std::chrono::milliseconds(40));
  {
    mcap::Reader r(path);
    EXPECT_EQ(r.scan().statistics.message_count, 0U);
    EXPECT_EQ(r.scan().channels.size(), 1U);  // channels are written at once
    EXPECT_EQ(r.scan().schemas.size(), 1U);
  }
  w.flush_if_due(std::chrono::steady_clock::now() + std::chrono::milliseconds(60));
  const std::uint64_t on_disk = w.bytes_written();
  EXPECT_EQ(on_disk, fs::file_size(path));
  {
    mcap::Reader r(path);
    EXPECT_FALSE(r.scan().has_summary);
    EXPECT_TRUE(r.scan().problems.empty()) << join(r.scan().problems);
    expect_messages(read_messages(r), msgs, 100, "after flush_if_due");
  }
  EXPECT_GT(w.uncompressed_bytes(), 0U);
  for (std::size_t i = 100; i < 200; ++i) w.write(msgs[i]);
  EXPECT_EQ(w.bytes_written(), on_disk);  // buffered
  w.flush();
  EXPECT_GT(w.bytes_written(), on_disk);
  {
    mcap::Reader r(path);
    expect_messages(read_messages(r), msgs, 200, "after flush");
  }
  w.close();
  mcap::Reader r(path);
  EXPECT_TRUE(r.scan().has_summary);
  EXPECT_EQ(r.scan().chunks.size(), 2U);
  expect_messages(read_messages(r), msgs, 200, "after close");
}

// --- 8. errors ------------------------------------------------------------------------------

TEST(Mcap, WriterReportsOpenAndWriteErrors) {
  const std::string missing = "/nonexistent-nanomrac-dir/x.mcap";
  try {
    mcap::Writer w(missing);
    FAIL() << "opened " << missing;
  } catch (const mcap::Error& e) {
    EXPECT_NE(std::string(e.what()).find(missing), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("No such file"), std::string::npos) << e.what();
  }
  try {
    mcap::Writer w("/dev/full");
    FAIL() << "wrote to /dev/full";
  } catch (const mcap::Error& e) {
    EXPECT_NE(std::string(e.what()).find("/dev/full"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("No space left"), std::string::npos) << e.what();
  }
  EXPECT_THROW(mcap::Reader r(missing), mcap::Error);
  TmpDir dir;
  spit(dir.file("junk"), "this is not an MCAP file at all");
  EXPECT_THROW(mcap::Reader r(dir.file("junk")), mcap::Error);
  spit(dir.file("empty"), "");
  EXPECT_THROW(mcap::Reader r(dir.file("empty")), mcap::Error);
}

namespace {

constexpr rlim_t kSizeLimit = 64 * 1024;

/// In a child process: writes past RLIMIT_FSIZE (SIGXFSZ ignored, so write(2) fails with
/// EFBIG), checks the error, then abandons the file (explicitly or through the destructor).
/// Exit code 0 when everything went as expected.
int write_past_the_limit(const std::string& path, const Content& c, bool explicit_abandon) {
  std::signal(SIGXFSZ, SIG_IGN);
  rlimit lim{kSizeLimit, kSizeLimit};
  if (::setrlimit(RLIMIT_FSIZE, &lim) != 0) return 10;
  try {
    mcap::Writer w(path, fast_options(mcap::Compression::none, 4096));
    for (const auto& s : c.schemas) w.add_schema(s);
    for (const auto& ch : c.channels) w.add_channel(ch);
    std::size_t i = 0;
    try {
      for (; i < c.messages.size(); ++i) w.write(c.messages[i]);
      return 11;  // never failed
    } catch (const mcap::Error& e) {
      const std::string what = e.what();
      if (what.find("File too large") == std::string::npos) return 12;
      if (what.find(path) == std::string::npos) return 13;
      if (what.find("offset") == std::string::npos) return 14;
    }
    if (w.is_open()) return 15;
    try {
      w.write(c.messages[0]);
      return 16;  // a failed writer must refuse
    } catch (const mcap::Error&) {
    }
    if (explicit_abandon) {
      w.abandon();
      w.abandon();
      w.close();  // nothing left to close: no throw
    }
  } catch (...) {
    return 17;
  }
  return 0;
}

}  // namespace

TEST(Mcap, WriteErrorAbandonsAReadableFile) {
  const Content c = make_content(2000, 0, 11);
  for (bool explicit_abandon : {true, false}) {
    SCOPED_TRACE(explicit_abandon ? "abandon()" : "destructor");
    TmpDir dir;
    const std::string path = dir.file("limited.mcap");
    const pid_t pid = ::fork();
    ASSERT_GE(pid, 0);
    if (pid == 0) ::_exit(write_past_the_limit(path, c, explicit_abandon));
    int status = 0;
    ASSERT_EQ(::waitpid(pid, &status, 0), pid);
    ASSERT_TRUE(WIFEXITED(status)) << status;
    ASSERT_EQ(WEXITSTATUS(status), 0);

    const std::uint64_t size = fs::file_size(path);
    EXPECT_LE(size, kSizeLimit);
    mcap::Reader r(path);
    const mcap::Scan& s = r.scan();
    EXPECT_FALSE(s.has_summary);
    // Truncated to the end of the last complete record: nothing to complain about.
    EXPECT_TRUE(s.problems.empty()) << join(s.problems);
    EXPECT_EQ(s.valid_end, size);
    EXPECT_GE(s.chunks.size(), 3U);
    const auto n = static_cast<std::size_t>(s.statistics.message_count);
    EXPECT_GT(n, 0U);
    EXPECT_LT(n, c.messages.size());
    expect_messages(read_messages(r), c.messages, n, "abandoned");

    const std::string fixed = dir.file("fixed.mcap");
    mcap::recover(path, fixed, fast_options(mcap::Compression::zstd, 1 << 20));
    mcap::Reader rf(fixed);
    EXPECT_TRUE(rf.scan().has_summary);
    expect_messages(read_messages(rf), c.messages, n, "recovered");
  }
}

TEST(Mcap, InvalidIdsAreRejected) {
  TmpDir dir;
  mcap::Writer w(dir.file("ids.mcap"), fast_options(mcap::Compression::zstd, 1024));
  auto what = [](auto&& f) -> std::string {
    try {
      f();
    } catch (const std::invalid_argument& e) {
      return e.what();
    }
    return "<no std::invalid_argument>";
  };
  EXPECT_NE(what([&] { w.add_schema({0, "zero", "e", ""}); }).find("0"), std::string::npos);
  w.add_schema({3, "three", "e", ""});
  EXPECT_NE(what([&] { w.add_schema({3, "again", "e", ""}); }).find("3"), std::string::npos);
  EXPECT_NE(what([&] { w.add_channel({1, 42, "/t", "cdr", {}}); }).find("42"), std::string::npos);
  w.add_channel({1, 3, "/t", "cdr", {}});
  w.add_channel({2, 0, "/no-schema", "cdr", {}});  // schema 0: allowed, no schema
  EXPECT_NE(what([&] { w.add_channel({2, 3, "/u", "cdr", {}}); }).find("2"), std::string::npos);
  EXPECT_NE(what([&] { w.write(mcap::Message{77, 0, 1, 1, {}}); }).find("77"), std::string::npos);
  w.write(mcap::Message{2, 0, 1, 1, {9}});
  w.close();
  mcap::Reader r(dir.file("ids.mcap"));
  EXPECT_TRUE(r.scan().has_summary);
  EXPECT_EQ(r.scan().channels.size(), 2U);
  EXPECT_EQ(r.scan().statistics.message_count, 1U);
  EXPECT_EQ(r.scan().statistics.schema_count, 1U);
}
