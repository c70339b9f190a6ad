#pragma once
// MCAP (https://mcap.dev/spec, format version "0"): a writer and a reader of the
// container, written here from the specification (no MCAP library is packaged for Debian).
// No DDS inside: the recorder, the CLI and the tests use it on plain bytes.
//
// File layout the Writer produces (a reader needs none of it but the records):
//   Magic | Header | Schema* Channel* (outside chunks, flushed at once, so a truncated
//   file always knows its channels) | { Chunk MessageIndex* | Attachment | Metadata }* |
//   DataEnd(data_section_crc) | summary: Schema* Channel* Statistics ChunkIndex*
//   AttachmentIndex* MetadataIndex* | SummaryOffset* | Footer(summary_crc) | Magic
// All integers little-endian; every record is opcode (u8) + length (u64) + content.
// CRCs are CRC-32 (ISO-HDLC, as zlib's crc32): Chunk.uncompressed_crc over the records
// inside the chunk, Attachment.crc over the attachment's fields before it, DataEnd over
// every byte of the file before the DataEnd record, Footer over the summary section up to
// and including Footer.summary_offset_start.
//
// Crash safety: messages are buffered in the open chunk; the chunk (and its message
// indexes) is compressed and written with write(2) when it reaches chunk_size bytes or
// when flush_if_due() finds it older than flush_interval, then fdatasync'ed if `sync`.
// A process killed at any moment leaves a file whose every complete chunk is readable.
//
// Not thread-safe: one thread per Writer / Reader. Not for an RT thread (allocates, does
// I/O).

#include <chrono>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

namespace nanomrac::mcap {

inline constexpr std::string_view kMagic{"\x89MCAP0\r\n", 8};

enum class Opcode : std::uint8_t {
  header = 0x01,
  footer = 0x02,
  schema = 0x03,
  channel = 0x04,
  message = 0x05,
  chunk = 0x06,
  message_index = 0x07,
  chunk_index = 0x08,
  attachment = 0x09,
  attachment_index = 0x0A,
  statistics = 0x0B,
  metadata = 0x0C,
  metadata_index = 0x0D,
  summary_offset = 0x0E,
  data_end = 0x0F,
};

/// The chunk compressions of the specification: "" (none), "zstd", "lz4" (LZ4 frame).
enum class Compression { none, zstd, lz4 };
/// "none" | "zstd" | "lz4" (the name used on the command line and in configuration).
std::string to_string(Compression c);
/// The name as written in Chunk.compression: "", "zstd", "lz4".
std::string_view spec_name(Compression c);
/// Parses "none", "zstd" or "lz4"; throws std::invalid_argument naming the value.
Compression parse_compression(const std::string& s);

/// Every failure of the writer or the reader: the message names the file, the offset
/// where it applies and the cause (errno text for I/O).
class Error : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// CRC-32 (ISO-HDLC): crc32(0, data) starts; crc32(previous, more) continues.
std::uint32_t crc32(std::uint32_t crc, const void* data, std::size_t size);

struct Header {
  std::string profile;
  std::string library;
};
struct Schema {
  std::uint16_t id = 0;  // > 0
  std::string name;
  std::string encoding;
  std::string data;
};
struct Channel {
  std::uint16_t id = 0;
  std::uint16_t schema_id = 0;
  std::string topic;
  std::string message_encoding;
  std::map<std::string, std::string> metadata;
};
struct Message {
  std::uint16_t channel_id = 0;
  std::uint32_t sequence = 0;
  std::uint64_t log_time = 0;      // ns
  std::uint64_t publish_time = 0;  // ns
  std::vector<std::uint8_t> data;
};
/// A message as the reader hands it out: `data` points into the reader's buffer, valid
/// during the callback only.
struct MessageView {
  std::uint16_t channel_id = 0;
  std::uint32_t sequence = 0;
  std::uint64_t log_time = 0;
  std::uint64_t publish_time = 0;
  const std::uint8_t* data = nullptr;
  std::size_t size = 0;
};
struct Attachment {
  std::uint64_t log_time = 0;
  std::uint64_t create_time = 0;
  std::string name;
  std::string media_type;
  std::string data;
};
struct Metadata {
  std::string name;
  std::map<std::string, std::string> entries;
};
struct Statistics {
  std::uint64_t message_count = 0;
  std::uint16_t schema_count = 0;
  std::uint32_t channel_count = 0;
  std::uint32_t attachment_count = 0;
  std::uint32_t metadata_count = 0;
  std::uint32_t chunk_count = 0;
  std::uint64_t message_start_time = 0;
  std::uint64_t message_end_time = 0;
  std::map<std::uint16_t, std::uint64_t> channel_message_counts;
};

/// Serialises one record (opcode, length, content) exactly as the specification lays it
/// out; the writer uses these, and the tests compare them with hand-made bytes.
namespace records {
std::string header(const Header& h);
std::string schema(const Schema& s);
std::string channel(const Channel& c);
std::string message(const MessageView& m);
std::string attachment(const Attachment& a);  // with its CRC
std::string metadata(const Metadata& m);
std::string statistics(const Statistics& s);
std::string data_end(std::uint32_t data_section_crc);
std::string footer(std::uint64_t summary_start, std::uint64_t summary_offset_start, std::uint32_t summary_crc);
}  // namespace records

struct WriterOptions {
  Compression compression = Compression::zstd;
  int zstd_level = 3;                                   // 1..19
  std::size_t chunk_size = 1 << 20;                     // uncompressed bytes that end a chunk
  std::chrono::milliseconds flush_interval{500};        // the longest a message waits in memory
  bool sync = true;                                     // fdatasync after each chunk
  std::string profile;                                  // Header.profile ("" = none)
  std::string library = "nanomrac";
};

class Writer {
 public:
  /// Creates (or truncates) the file and writes Magic + Header; throws Error naming the
  /// path and errno when it cannot.
  Writer(const std::string& path, WriterOptions options = {});
  /// Closes (summary, footer) if still open; errors are swallowed (call close() to see them).
  ~Writer();
  Writer(const Writer&) = delete;
  Writer& operator=(const Writer&) = delete;

  /// Schemas and channels: written at once outside any chunk (and again in the summary).
  /// Ids are the caller's: schema ids > 0 and unique, channel ids unique, a channel's
  /// schema added before it; throws std::invalid_argument otherwise.
  void add_schema(const Schema& s);
  void add_channel(const Channel& c);
  /// Appends to the open chunk; ends the chunk when it reaches chunk_size. The channel
  /// must have been added (std::invalid_argument otherwise).
  void write(const MessageView& m);
  void write(const Message& m);
  /// Ends the open chunk, then writes the record outside chunks.
  void write_attachment(const Attachment& a);
  void write_metadata(const Metadata& m);
  /// Ends the open chunk if its first message was buffered at least flush_interval
  /// before `now` (call it periodically, e.g. every 100 ms).
  void flush_if_due(std::chrono::steady_clock::time_point now = std::chrono::steady_clock::now());
  /// Ends the open chunk (if any message is in it): compress, write, fdatasync.
  void flush();
  /// Flush, DataEnd, the summary section, Footer, Magic; fdatasync; closes the file.
  /// Idempotent. Throws Error on an I/O failure (the file is then abandoned, see below).
  void close();
  /// After an I/O error (disk full ...): truncates the file to the end of its last
  /// complete record and closes it without a summary, so that it stays readable up to
  /// its last complete chunk (`mrac record recover` adds the summary later). Never
  /// throws. Every write after a failure throws Error at once.
  void abandon() noexcept;

  [[nodiscard]] bool is_open() const;
  [[nodiscard]] const std::string& path() const;
  /// Bytes in the file so far (complete records written).
  [[nodiscard]] std::uint64_t bytes_written() const;
  /// Uncompressed bytes of the records written into chunks so far.
  [[nodiscard]] std::uint64_t uncompressed_bytes() const;
  [[nodiscard]] const Statistics& statistics() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

/// One chunk as the reader found it.
struct ChunkInfo {
  std::uint64_t offset = 0;  // of the Chunk record
  std::uint64_t length = 0;  // of the whole record
  std::string compression;   // as in the file: "", "zstd", "lz4"
  std::uint64_t compressed_size = 0;
  std::uint64_t uncompressed_size = 0;
  std::uint64_t message_start_time = 0;
  std::uint64_t message_end_time = 0;
  std::uint64_t message_count = 0;
};

/// What a linear scan of a file found. A scan never throws for a damaged or truncated
/// file: it stops at the first incomplete record and says so in `problems`.
struct Scan {
  Header header;
  std::map<std::uint16_t, Schema> schemas;
  std::map<std::uint16_t, Channel> channels;
  std::vector<Metadata> metadata;
  std::vector<Attachment> attachments;
  std::vector<ChunkInfo> chunks;
  Statistics statistics;            // counted by the scan (not copied from the summary)
  bool has_summary = false;         // DataEnd, a summary, a Footer and the closing Magic, CRCs right
  std::uint64_t file_size = 0;
  std::uint64_t valid_end = 0;      // end of the last complete record of the data section
  std::vector<std::string> problems;  // "truncated Chunk record at offset 123456 (...)"
};

class Reader {
 public:
  /// Reads the file (a copy: safe against a writer truncating it meanwhile) and scans it;
  /// throws Error only when the file cannot be opened or does
  /// not start with the MCAP magic and a Header record. `max_bytes`: its first bytes only,
  /// scanned as a file truncated there (a recording still being written: its header,
  /// channels and first metadata without reading it whole).
  explicit Reader(const std::string& path, std::uint64_t max_bytes = UINT64_MAX);
  ~Reader();
  Reader(const Reader&) = delete;
  Reader& operator=(const Reader&) = delete;

  [[nodiscard]] const Scan& scan() const;
  /// Every message of the complete chunks (and any outside chunks), in file order; `f`
  /// returns false to stop early. Chunk CRC mismatches are reported in scan().problems
  /// and their messages skipped.
  void for_each_message(const std::function<bool(const MessageView&)>& f) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

/// Rewrites `in` (complete or truncated) into `out` with a summary: every schema,
/// channel, metadata, attachment and message a Reader finds, in order, with the same
/// ids and times, re-chunked with `options`. `out` may equal `in` (written to a
/// temporary file beside it, then renamed). Returns the scan of the input.
Scan recover(const std::string& in, const std::string& out, WriterOptions options = {});

}  // namespace nanomrac::mcap
