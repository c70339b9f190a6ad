// MCAP writer, reader and recovery, written from https://mcap.dev/spec (see mcap.hpp).

#include "mcap/mcap.hpp"

#include <fcntl.h>
#include <lz4frame.h>
#include <sys/stat.h>
#include <unistd.h>
#include <zstd.h>

#include <algorithm>
#include <array>
#include <bitset>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <limits>
#include <new>
#include <system_error>
#include <utility>

namespace nanomrac::mcap {
namespace {

using u8 = std::uint8_t;
using u16 = std::uint16_t;
using u32 = std::uint32_t;
using u64 = std::uint64_t;

// --- CRC-32 (ISO-HDLC, reflected polynomial 0xEDB88320), slicing-by-8 -------------------

using CrcTables = std::array<std::array<u32, 256>, 8>;

constexpr CrcTables make_crc_tables() {
  CrcTables t{};
  for (u32 i = 0; i < 256; ++i) {
    u32 c = i;
    for (int k = 0; k < 8; ++k) c = (c & 1U) != 0 ? 0xEDB88320U ^ (c >> 1) : c >> 1;
    t[0][i] = c;
  }
  for (u32 i = 0; i < 256; ++i) {
    for (std::size_t s = 1; s < 8; ++s) t[s][i] = (t[s - 1][i] >> 8) ^ t[0][t[s - 1][i] & 0xFFU];
  }
  return t;
}
constexpr CrcTables kCrc = make_crc_tables();

// --- little-endian encoding ----------------------------------------------------------------

inline u16 ld16(const u8* p) { return static_cast<u16>(p[0] | (p[1] << 8)); }
inline u32 ld32(const u8* p) {
  return static_cast<u32>(p[0]) | (static_cast<u32>(p[1]) << 8) | (static_cast<u32>(p[2]) << 16) |
         (static_cast<u32>(p[3]) << 24);
}
inline u64 ld64(const u8* p) { return static_cast<u64>(ld32(p)) | (static_cast<u64>(ld32(p + 4)) << 32); }

inline void st16(char* p, u16 v) {
  p[0] = static_cast<char>(v);
  p[1] = static_cast<char>(v >> 8);
}
inline void st32(char* p, u32 v) {
  for (int i = 0; i < 4; ++i) p[i] = static_cast<char>(v >> (8 * i));
}
inline void st64(char* p, u64 v) {
  for (int i = 0; i < 8; ++i) p[i] = static_cast<char>(v >> (8 * i));
}

inline void put8(std::string& b, u8 v) { b.push_back(static_cast<char>(v)); }
inline void put16(std::string& b, u16 v) {
  char c[2];
  st16(c, v);
  b.append(c, 2);
}
inline void put32(std::string& b, u32 v) {
  char c[4];
  st32(c, v);
  b.append(c, 4);
}
inline void put64(std::string& b, u64 v) {
  char c[8];
  st64(c, v);
  b.append(c, 8);
}
u32 len32(std::size_t n, const char* what) {
  if (n > std::numeric_limits<u32>::max()) {
    throw std::length_error(std::string("mcap: ") + what + " longer than 4 GiB");
  }
  return static_cast<u32>(n);
}
inline void put_str(std::string& b, std::string_view s) {
  put32(b, len32(s.size(), "string"));
  b.append(s);
}
void put_map(std::string& b, const std::map<std::string, std::string>& m) {
  std::size_t n = 0;
  for (const auto& [k, v] : m) n += 8 + k.size() + v.size();
  put32(b, len32(n, "map"));
  for (const auto& [k, v] : m) {
    put_str(b, k);
    put_str(b, v);
  }
}

/// Appends the opcode and a length placeholder; returns where the record starts.
inline std::size_t begin(std::string& b, Opcode op) {
  const std::size_t at = b.size();
  put8(b, static_cast<u8>(op));
  put64(b, 0);
  return at;
}
/// Patches the length of the record begun at `at`.
inline void end(std::string& b, std::size_t at) { st64(b.data() + at + 1, b.size() - at - 9); }

// --- the records the header does not expose ------------------------------------------------

struct ChunkIndexEntry {
  u64 message_start_time = 0;
  u64 message_end_time = 0;
  u64 chunk_start_offset = 0;
  u64 chunk_length = 0;
  std::map<u16, u64> message_index_offsets;
  u64 message_index_length = 0;
  u64 compressed_size = 0;
  u64 uncompressed_size = 0;
};
struct AttachmentIndexEntry {
  u64 offset = 0;
  u64 length = 0;
  u64 log_time = 0;
  u64 create_time = 0;
  u64 data_size = 0;
  std::string name;
  std::string media_type;
};
struct MetadataIndexEntry {
  u64 offset = 0;
  u64 length = 0;
  std::string name;
};

void put_chunk_index(std::string& b, const ChunkIndexEntry& c, std::string_view compression) {
  const auto at = begin(b, Opcode::chunk_index);
  put64(b, c.message_start_time);
  put64(b, c.message_end_time);
  put64(b, c.chunk_start_offset);
  put64(b, c.chunk_length);
  put32(b, len32(c.message_index_offsets.size() * 10, "map"));
  for (const auto& [ch, off] : c.message_index_offsets) {
    put16(b, ch);
    put64(b, off);
  }
  put64(b, c.message_index_length);
  put_str(b, compression);
  put64(b, c.compressed_size);
  put64(b, c.uncompressed_size);
  end(b, at);
}
void put_attachment_index(std::string& b, const AttachmentIndexEntry& a) {
  const auto at = begin(b, Opcode::attachment_index);
  put64(b, a.offset);
  put64(b, a.length);
  put64(b, a.log_time);
  put64(b, a.create_time);
  put64(b, a.data_size);
  put_str(b, a.name);
  put_str(b, a.media_type);
  end(b, at);
}
void put_metadata_index(std::string& b, const MetadataIndexEntry& m) {
  const auto at = begin(b, Opcode::metadata_index);
  put64(b, m.offset);
  put64(b, m.length);
  put_str(b, m.name);
  end(b, at);
}
void put_summary_offset(std::string& b, Opcode group, u64 start, u64 length) {
  const auto at = begin(b, Opcode::summary_offset);
  put8(b, static_cast<u8>(group));
  put64(b, start);
  put64(b, length);
  end(b, at);
}

std::string record_name(u8 op) {
  switch (static_cast<Opcode>(op)) {
    case Opcode::header: return "Header";
    case Opcode::footer: return "Footer";
    case Opcode::schema: return "Schema";
    case Opcode::channel: return "Channel";
    case Opcode::message: return "Message";
    case Opcode::chunk: return "Chunk";
    case Opcode::message_index: return "Message Index";
    case Opcode::chunk_index: return "Chunk Index";
    case Opcode::attachment: return "Attachment";
    case Opcode::attachment_index: return "Attachment Index";
    case Opcode::statistics: return "Statistics";
    case Opcode::metadata: return "Metadata";
    case Opcode::metadata_index: return "Metadata Index";
    case Opcode::summary_offset: return "Summary Offset";
    case Opcode::data_end: return "Data End";
  }
  char buf[32];
  std::snprintf(buf, sizeof buf, "unknown (opcode 0x%02X)", static_cast<unsigned>(op));
  return buf;
}

std::string errno_text(int e) { return std::strerror(e); }

// --- parsing --------------------------------------------------------------------------------

struct Malformed {};

/// Reads fields from a record's content; throws Malformed when it runs out of bytes.
struct Cursor {
  const u8* p;
  const u8* e;
  Cursor(const u8* begin, std::size_t n) : p(begin), e(begin + n) {}
  [[nodiscard]] std::size_t left() const { return static_cast<std::size_t>(e - p); }
  void need(u64 n) const {
    if (left() < n) throw Malformed{};
  }
  u8 r8() {
    need(1);
    return *p++;
  }
  u16 r16() {
    need(2);
    const u16 v = ld16(p);
    p += 2;
    return v;
  }
  u32 r32() {
    need(4);
    const u32 v = ld32(p);
    p += 4;
    return v;
  }
  u64 r64() {
    need(8);
    const u64 v = ld64(p);
    p += 8;
    return v;
  }
  const u8* take(u64 n) {
    need(n);
    const u8* at = p;
    p += n;
    return at;
  }
  std::string str() {
    const u32 n = r32();
    const u8* s = take(n);
    return {reinterpret_cast<const char*>(s), n};
  }
  std::string bytes32() { return str(); }
  std::map<std::string, std::string> string_map() {
    const u32 n = r32();
    Cursor sub(take(n), n);
    std::map<std::string, std::string> m;
    while (sub.left() > 0) {
      std::string k = sub.str();
      m[std::move(k)] = sub.str();
    }
    return m;
  }
};

Schema parse_schema(Cursor c) {
  Schema s;
  s.id = c.r16();
  s.name = c.str();
  s.encoding = c.str();
  s.data = c.bytes32();
  return s;
}
Channel parse_channel(Cursor c) {
  Channel ch;
  ch.id = c.r16();
  ch.schema_id = c.r16();
  ch.topic = c.str();
  ch.message_encoding = c.str();
  ch.metadata = c.string_map();
  return ch;
}
constexpr std::size_t kMessageFixed = 2 + 4 + 8 + 8;
MessageView parse_message(const u8* content, u64 len) {
  if (len < kMessageFixed) throw Malformed{};
  MessageView m;
  m.channel_id = ld16(content);
  m.sequence = ld32(content + 2);
  m.log_time = ld64(content + 6);
  m.publish_time = ld64(content + 14);
  m.data = content + kMessageFixed;
  m.size = static_cast<std::size_t>(len - kMessageFixed);
  return m;
}

/// A growable byte buffer that is not zero-filled.
struct Buffer {
  std::unique_ptr<u8[]> p;
  std::size_t cap = 0;
  u8* get(std::size_t n) {
    if (n > cap || !p) {
      p = std::make_unique_for_overwrite<u8[]>(std::max<std::size_t>(n, 1));
      cap = std::max<std::size_t>(n, 1);
    }
    return p.get();
  }
};

enum class ChunkComp { none, zstd, lz4, unknown };
ChunkComp chunk_comp(std::string_view name) {
  if (name.empty()) return ChunkComp::none;
  if (name == "zstd") return ChunkComp::zstd;
  if (name == "lz4") return ChunkComp::lz4;
  return ChunkComp::unknown;
}

/// Decompression contexts, reused across chunks.
struct Decompressor {
  ZSTD_DCtx* zstd = nullptr;
  LZ4F_dctx* lz4 = nullptr;
  Buffer out;
  Decompressor() = default;
  Decompressor(const Decompressor&) = delete;
  Decompressor& operator=(const Decompressor&) = delete;
  ~Decompressor() {
    if (zstd != nullptr) ZSTD_freeDCtx(zstd);
    if (lz4 != nullptr) LZ4F_freeDecompressionContext(lz4);
  }

  /// Returns the uncompressed records, or nullptr with `err` set.
  const u8* run(ChunkComp comp, const u8* src, u64 n, u64 usize, std::string& err) {
    if (comp == ChunkComp::none) {
      if (usize != n) {
        err = "uncompressed_size " + std::to_string(usize) + " differs from the records' size " + std::to_string(n);
        return nullptr;
      }
      return src;
    }
    if (comp == ChunkComp::unknown) {
      err = "unsupported compression";
      return nullptr;
    }
    // A corrupted size must not make us allocate the address space.
    constexpr u64 kMaxChunk = u64{1} << 36;
    if (usize > kMaxChunk) {
      err = "implausible uncompressed_size " + std::to_string(usize);
      return nullptr;
    }
    u8* dst = nullptr;
    try {
      dst = out.get(static_cast<std::size_t>(usize));
    } catch (const std::bad_alloc&) {
      err = "cannot allocate " + std::to_string(usize) + " bytes";
      return nullptr;
    }
    if (comp == ChunkComp::zstd) {
      if (zstd == nullptr) zstd = ZSTD_createDCtx();
      if (zstd == nullptr) {
        err = "ZSTD_createDCtx failed";
        return nullptr;
      }
      const std::size_t r = ZSTD_decompressDCtx(zstd, dst, static_cast<std::size_t>(usize), src, static_cast<std::size_t>(n));
      if (ZSTD_isError(r) != 0U) {
        err = std::string("zstd: ") + ZSTD_getErrorName(r);
        return nullptr;
      }
      if (r != usize) {
        err = "zstd: " + std::to_string(r) + " bytes decompressed, uncompressed_size is " + std::to_string(usize);
        return nullptr;
      }
      return dst;
    }
    // LZ4 frame
    if (lz4 == nullptr) {
      if (LZ4F_isError(LZ4F_createDecompressionContext(&lz4, LZ4F_VERSION)) != 0U) {
        lz4 = nullptr;
        err = "LZ4F_createDecompressionContext failed";
        return nullptr;
      }
    }
    LZ4F_resetDecompressionContext(lz4);
    const u8* s = src;
    std::size_t s_left = static_cast<std::size_t>(n);
    u8* d = dst;
    std::size_t d_left = static_cast<std::size_t>(usize);
    for (;;) {
      std::size_t dsz = d_left;
      std::size_t ssz = s_left;
      const std::size_t r = LZ4F_decompress(lz4, d, &dsz, s, &ssz, nullptr);
      if (LZ4F_isError(r) != 0U) {
        err = std::string("lz4: ") + LZ4F_getErrorName(r);
        return nullptr;
      }
      d += dsz;
      d_left -= dsz;
      s += ssz;
      s_left -= ssz;
      if (r == 0) break;  // end of frame
      if (dsz == 0 && ssz == 0) {
        err = s_left == 0 ? "lz4: truncated frame" : "lz4: more data than uncompressed_size";
        return nullptr;
      }
    }
    if (d_left != 0) {
      err = "lz4: " + std::to_string(usize - d_left) + " bytes decompressed, uncompressed_size is " +
            std::to_string(usize);
      return nullptr;
    }
    return dst;
  }
};

}  // namespace

// --- public helpers -------------------------------------------------------------------------

std::uint32_t crc32(std::uint32_t crc, const void* data, std::size_t size) {
  const auto* p = static_cast<const u8*>(data);
  crc = ~crc;
  while (size >= 8) {
    const u32 lo = ld32(p) ^ crc;
    const u32 hi = ld32(p + 4);
    crc = kCrc[7][lo & 0xFFU] ^ kCrc[6][(lo >> 8) & 0xFFU] ^ kCrc[5][(lo >> 16) & 0xFFU] ^ kCrc[4][lo >> 24] ^
          kCrc[3][hi & 0xFFU] ^ kCrc[2][(hi >> 8) & 0xFFU] ^ kCrc[1][(hi >> 16) & 0xFFU] ^ kCrc[0][hi >> 24];
    p += 8;
    size -= 8;
  }
  while (size-- > 0) crc = kCrc[0][(crc ^ *p++) & 0xFFU] ^ (crc >> 8);
  return ~crc;
}

std::string to_string(Compression c) {
  switch (c) {
    case Compression::none: return "none";
    case Compression::zstd: return "zstd";
    case Compression::lz4: return "lz4";
  }
  return "none";
}

std::string_view spec_name(Compression c) {
  switch (c) {
    case Compression::none: return "";
    case Compression::zstd: return "zstd";
    case Compression::lz4: return "lz4";
  }
  return "";
}

Compression parse_compression(const std::string& s) {
  if (s == "none") return Compression::none;
  if (s == "zstd") return Compression::zstd;
  if (s == "lz4") return Compression::lz4;
  throw std::invalid_argument("mcap: unknown compression '" + s + "' (expected none, zstd or lz4)");
}

namespace records {

std::string header(const Header& h) {
  std::string b;
  const auto at = begin(b, Opcode::header);
  put_str(b, h.profile);
  put_str(b, h.library);
  end(b, at);
  return b;
}

std::string schema(const Schema& s) {
  std::string b;
  const auto at = begin(b, Opcode::schema);
  put16(b, s.id);
  put_str(b, s.name);
  put_str(b, s.encoding);
  put32(b, len32(s.data.size(), "schema data"));
  b.append(s.data);
  end(b, at);
  return b;
}

std::string channel(const Channel& c) {
  std::string b;
  const auto at = begin(b, Opcode::channel);
  put16(b, c.id);
  put16(b, c.schema_id);
  put_str(b, c.topic);
  put_str(b, c.message_encoding);
  put_map(b, c.metadata);
  end(b, at);
  return b;
}

std::string message(const MessageView& m) {
  std::string b;
  b.reserve(9 + kMessageFixed + m.size);
  const auto at = begin(b, Opcode::message);
  put16(b, m.channel_id);
  put32(b, m.sequence);
  put64(b, m.log_time);
  put64(b, m.publish_time);
  if (m.size > 0) b.append(reinterpret_cast<const char*>(m.data), m.size);
  end(b, at);
  return b;
}

std::string attachment(const Attachment& a) {
  std::string b;
  const auto at = begin(b, Opcode::attachment);
  put64(b, a.log_time);
  put64(b, a.create_time);
  put_str(b, a.name);
  put_str(b, a.media_type);
  put64(b, a.data.size());
  b.append(a.data);
  put32(b, crc32(0, b.data() + at + 9, b.size() - at - 9));
  end(b, at);
  return b;
}

std::string metadata(const Metadata& m) {
  std::string b;
  const auto at = begin(b, Opcode::metadata);
  put_str(b, m.name);
  put_map(b, m.entries);
  end(b, at);
  return b;
}

std::string statistics(const Statistics& s) {
  std::string b;
  const auto at = begin(b, Opcode::statistics);
  put64(b, s.message_count);
  put16(b, s.schema_count);
  put32(b, s.channel_count);
  put32(b, s.attachment_count);
  put32(b, s.metadata_count);
  put32(b, s.chunk_count);
  put64(b, s.message_start_time);
  put64(b, s.message_end_time);
  put32(b, len32(s.channel_message_counts.size() * 10, "map"));
  for (const auto& [ch, n] : s.channel_message_counts) {
    put16(b, ch);
    put64(b, n);
  }
  end(b, at);
  return b;
}

std::string data_end(std::uint32_t data_section_crc) {
  std::string b;
  const auto at = begin(b, Opcode::data_end);
  put32(b, data_section_crc);
  end(b, at);
  return b;
}

std::string footer(std::uint64_t summary_start, std::uint64_t summary_offset_start, std::uint32_t summary_crc) {
  std::string b;
  const auto at = begin(b, Opcode::footer);
  put64(b, summary_start);
  put64(b, summary_offset_start);
  put32(b, summary_crc);
  end(b, at);
  return b;
}

}  // namespace records

// --- Writer ---------------------------------------------------------------------------------

struct Writer::Impl {
  std::string path;
  WriterOptions opt;
  int fd = -1;
  bool failed = false;
  std::string failure;  // the first error, repeated by every later call

  u64 offset = 0;  // bytes of complete records in the file (the "good end")
  u32 data_crc = 0;
  u64 uncompressed_total = 0;
  Statistics stats;

  std::map<u16, Schema> schemas;
  std::map<u16, Channel> channels;
  std::bitset<65536> channel_known;

  // The open chunk: uncompressed Message records + per-channel (log_time, offset) entries.
  std::string chunk;
  u64 chunk_start_time = 0;
  u64 chunk_end_time = 0;
  std::chrono::steady_clock::time_point chunk_opened{};
  std::map<u16, std::vector<std::pair<u64, u64>>> index;

  std::string compressed;
  std::string out;
  ZSTD_CCtx* zctx = nullptr;

  std::vector<ChunkIndexEntry> chunk_indexes;
  std::vector<AttachmentIndexEntry> attachment_indexes;
  std::vector<MetadataIndexEntry> metadata_indexes;

  Impl() = default;
  Impl(const Impl&) = delete;
  Impl& operator=(const Impl&) = delete;
  ~Impl() {
    if (zctx != nullptr) ZSTD_freeCCtx(zctx);
    if (fd >= 0) ::close(fd);
  }

  [[noreturn]] void fail(const std::string& what, u64 at, int e) {
    failed = true;
    failure = path + ": " + what + " at offset " + std::to_string(at) + ": " + errno_text(e);
    throw Error(failure);
  }

  void check_usable() const {
    if (failed) throw Error(failure);
    if (fd < 0) throw Error(path + ": the MCAP writer is closed");
  }

  void write_all(const char* data, std::size_t n) {
    std::size_t done = 0;
    while (done < n) {
      const ssize_t w = ::write(fd, data + done, n - done);
      if (w < 0) {
        if (errno == EINTR) continue;
        fail("write failed", offset + done, errno);
      }
      if (w == 0) fail("write failed", offset + done, EIO);
      done += static_cast<std::size_t>(w);
    }
    data_crc = mcap::crc32(data_crc, data, n);
    offset += n;
  }
  void write_all(const std::string& s) { write_all(s.data(), s.size()); }

  void sync() {
    if (::fdatasync(fd) != 0 && errno != EINVAL) fail("fdatasync failed", offset, errno);
  }

  void end_chunk() {
    if (chunk.empty()) return;
    const std::size_t n = chunk.size();
    const char* recs = chunk.data();
    std::size_t rsize = n;
    switch (opt.compression) {
      case Compression::none: break;
      case Compression::zstd: {
        if (zctx == nullptr) zctx = ZSTD_createCCtx();
        if (zctx == nullptr) throw Error(path + ": ZSTD_createCCtx failed");
        const std::size_t bound = ZSTD_compressBound(n);
        if (compressed.size() < bound) compressed.resize(bound);
        const std::size_t r = ZSTD_compressCCtx(zctx, compressed.data(), bound, chunk.data(), n, opt.zstd_level);
        if (ZSTD_isError(r) != 0U) {
          failed = true;
          failure = path + ": zstd compression failed at offset " + std::to_string(offset) + ": " + ZSTD_getErrorName(r);
          throw Error(failure);
        }
        recs = compressed.data();
        rsize = r;
        break;
      }
      case Compression::lz4: {
        LZ4F_preferences_t prefs;
        std::memset(&prefs, 0, sizeof prefs);
        prefs.frameInfo.contentSize = n;
        const std::size_t bound = LZ4F_compressFrameBound(n, &prefs);
        if (compressed.size() < bound) compressed.resize(bound);
        const std::size_t r = LZ4F_compressFrame(compressed.data(), bound, chunk.data(), n, &prefs);
        if (LZ4F_isError(r) != 0U) {
          failed = true;
          failure = path + ": lz4 compression failed at offset " + std::to_string(offset) + ": " + LZ4F_getErrorName(r);
          throw Error(failure);
        }
        recs = compressed.data();
        rsize = r;
        break;
      }
    }
    const std::string_view comp = spec_name(opt.compression);
    const u32 ucrc = mcap::crc32(0, chunk.data(), n);

    out.clear();
    const auto at = begin(out, Opcode::chunk);
    put64(out, chunk_start_time);
    put64(out, chunk_end_time);
    put64(out, n);
    put32(out, ucrc);
    put_str(out, comp);
    put64(out, rsize);
    out.append(recs, rsize);
    end(out, at);

    ChunkIndexEntry ci;
    ci.message_start_time = chunk_start_time;
    ci.message_end_time = chunk_end_time;
    ci.chunk_start_offset = offset;
    ci.chunk_length = out.size();
    ci.compressed_size = rsize;
    ci.uncompressed_size = n;
    for (const auto& [ch, entries] : index) {
      if (entries.empty()) continue;
      ci.message_index_offsets[ch] = offset + out.size();
      const auto mi = begin(out, Opcode::message_index);
      put16(out, ch);
      put32(out, len32(entries.size() * 16, "message index"));
      for (const auto& [t, o] : entries) {
        put64(out, t);
        put64(out, o);
      }
      end(out, mi);
    }
    ci.message_index_length = out.size() - ci.chunk_length;

    write_all(out);
    if (opt.sync) sync();

    chunk_indexes.push_back(std::move(ci));
    ++stats.chunk_count;
    uncompressed_total += n;
    chunk.clear();
    for (auto& [ch, entries] : index) entries.clear();
  }

  void append_message(const MessageView& m) {
    check_usable();
    if (!channel_known[m.channel_id]) {
      throw std::invalid_argument("mcap: message on unknown channel id " + std::to_string(m.channel_id));
    }
    if (chunk.empty()) {
      chunk_opened = std::chrono::steady_clock::now();
      chunk_start_time = m.log_time;
      chunk_end_time = m.log_time;
    } else {
      chunk_start_time = std::min(chunk_start_time, m.log_time);
      chunk_end_time = std::max(chunk_end_time, m.log_time);
    }
    const u64 at = chunk.size();
    char h[9 + kMessageFixed];
    h[0] = static_cast<char>(Opcode::message);
    st64(h + 1, kMessageFixed + m.size);
    st16(h + 9, m.channel_id);
    st32(h + 11, m.sequence);
    st64(h + 15, m.log_time);
    st64(h + 23, m.publish_time);
    chunk.append(h, sizeof h);
    if (m.size > 0) chunk.append(reinterpret_cast<const char*>(m.data), m.size);
    index[m.channel_id].emplace_back(m.log_time, at);

    if (stats.message_count == 0) {
      stats.message_start_time = m.log_time;
      stats.message_end_time = m.log_time;
    } else {
      stats.message_start_time = std::min(stats.message_start_time, m.log_time);
      stats.message_end_time = std::max(stats.message_end_time, m.log_time);
    }
    ++stats.message_count;
    ++stats.channel_message_counts[m.channel_id];

    if (chunk.size() >= opt.chunk_size) end_chunk();
  }

  void write_close() {
    end_chunk();
    write_all(records::data_end(data_crc));

    const u64 summary_start = offset;
    out.clear();
    struct Group {
      Opcode op;
      u64 start;
      u64 length;
    };
    std::vector<Group> groups;
    auto group = [&](Opcode op, auto&& fill) {
      const std::size_t s = out.size();
      fill();
      if (out.size() > s) groups.push_back({op, summary_start + s, out.size() - s});
    };
    group(Opcode::schema, [&] {
      for (const auto& [id, s] : schemas) out += records::schema(s);
    });
    group(Opcode::channel, [&] {
      for (const auto& [id, c] : channels) out += records::channel(c);
    });
    group(Opcode::statistics, [&] { out += records::statistics(stats); });
    group(Opcode::chunk_index, [&] {
      for (const auto& c : chunk_indexes) put_chunk_index(out, c, spec_name(opt.compression));
    });
    group(Opcode::attachment_index, [&] {
      for (const auto& a : attachment_indexes) put_attachment_index(out, a);
    });
    group(Opcode::metadata_index, [&] {
      for (const auto& m : metadata_indexes) put_metadata_index(out, m);
    });
    const u64 summary_offset_start = summary_start + out.size();
    for (const auto& g : groups) put_summary_offset(out, g.op, g.start, g.length);

    const std::size_t footer_at = out.size();
    out += records::footer(summary_start, summary_offset_start, 0);
    const u32 crc = mcap::crc32(0, out.data(), footer_at + 1 + 8 + 8 + 8);
    st32(out.data() + footer_at + 1 + 8 + 16, crc);
    out.append(kMagic);

    write_all(out);
    sync();
    const int rc = ::close(fd);
    const int e = errno;
    fd = -1;
    if (rc != 0 && e != EINTR) fail("close failed", offset, e);
  }
};

Writer::Writer(const std::string& path, WriterOptions options) : impl_(std::make_unique<Impl>()) {
  Impl& w = *impl_;
  w.path = path;
  w.opt = std::move(options);
  // 0640: recordings are the lab's data, not every local user's (a lab group may read them).
  w.fd = ::open(path.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0640);
  if (w.fd < 0) throw Error(path + ": " + errno_text(errno));
  w.chunk.reserve(std::min<std::size_t>(w.opt.chunk_size, std::size_t{64} << 20) + 4096);
  std::string head(kMagic);
  head += records::header(Header{w.opt.profile, w.opt.library});
  w.write_all(head);  // throws; ~Impl closes the fd
  if (w.opt.sync) w.sync();
}

Writer::~Writer() {
  if (!impl_) return;
  try {
    if (impl_->failed) {
      abandon();
    } else {
      close();
    }
  } catch (...) {
    abandon();
  }
}

void Writer::add_schema(const Schema& s) {
  Impl& w = *impl_;
  w.check_usable();
  if (s.id == 0) throw std::invalid_argument("mcap: schema id 0 is reserved (schema '" + s.name + "')");
  if (w.schemas.count(s.id) != 0) throw std::invalid_argument("mcap: duplicate schema id " + std::to_string(s.id));
  w.end_chunk();
  w.write_all(records::schema(s));
  w.schemas.emplace(s.id, s);
  ++w.stats.schema_count;
}

void Writer::add_channel(const Channel& c) {
  Impl& w = *impl_;
  w.check_usable();
  if (w.channel_known[c.id]) throw std::invalid_argument("mcap: duplicate channel id " + std::to_string(c.id));
  if (c.schema_id != 0 && w.schemas.count(c.schema_id) == 0) {
    throw std::invalid_argument("mcap: channel id " + std::to_string(c.id) + " ('" + c.topic + "') uses unknown schema id " +
                                std::to_string(c.schema_id));
  }
  w.end_chunk();
  w.write_all(records::channel(c));
  w.channels.emplace(c.id, c);
  w.channel_known[c.id] = true;
  ++w.stats.channel_count;
}

void Writer::write(const MessageView& m) { impl_->append_message(m); }

void Writer::write(const Message& m) {
  MessageView v;
  v.channel_id = m.channel_id;
  v.sequence = m.sequence;
  v.log_time = m.log_time;
  v.publish_time = m.publish_time;
  v.data = m.data.data();
  v.size = m.data.size();
  impl_->append_message(v);
}

void Writer::write_attachment(const Attachment& a) {
  Impl& w = *impl_;
  w.check_usable();
  w.end_chunk();
  const std::string rec = records::attachment(a);
  AttachmentIndexEntry ai{w.offset, rec.size(), a.log_time, a.create_time, a.data.size(), a.name, a.media_type};
  w.write_all(rec);
  if (w.opt.sync) w.sync();
  w.attachment_indexes.push_back(std::move(ai));
  ++w.stats.attachment_count;
}

void Writer::write_metadata(const Metadata& m) {
  Impl& w = *impl_;
  w.check_usable();
  w.end_chunk();
  const std::string rec = records::metadata(m);
  MetadataIndexEntry mi{w.offset, rec.size(), m.name};
  w.write_all(rec);
  if (w.opt.sync) w.sync();
  w.metadata_indexes.push_back(std::move(mi));
  ++w.stats.metadata_count;
}

void Writer::flush_if_due(std::chrono::steady_clock::time_point now) {
  Impl& w = *impl_;
  if (w.failed) throw Error(w.failure);
  if (w.fd < 0 || w.chunk.empty()) return;
  if (now - w.chunk_opened >= w.opt.flush_interval) w.end_chunk();
}

void Writer::flush() {
  Impl& w = *impl_;
  if (w.failed) throw Error(w.failure);
  if (w.fd < 0) return;
  w.end_chunk();
}

void Writer::close() {
  Impl& w = *impl_;
  if (w.fd < 0) return;  // closed or abandoned already
  if (w.failed) {
    const std::string msg = w.failure;
    abandon();
    throw Error(msg);
  }
  try {
    w.write_close();
  } catch (const Error&) {
    w.failed = true;
    if (w.failure.empty()) w.failure = w.path + ": close failed";
    abandon();
    throw;
  }
}

void Writer::abandon() noexcept {
  Impl& w = *impl_;
  if (w.fd < 0) return;
  if (::ftruncate(w.fd, static_cast<off_t>(w.offset)) != 0) {
    // Not a regular file (or the disk refuses): nothing more can be done.
  }
  ::close(w.fd);
  w.fd = -1;
}

bool Writer::is_open() const { return impl_->fd >= 0 && !impl_->failed; }
const std::string& Writer::path() const { return impl_->path; }
std::uint64_t Writer::bytes_written() const { return impl_->offset; }
std::uint64_t Writer::uncompressed_bytes() const { return impl_->uncompressed_total; }
const Statistics& Writer::statistics() const { return impl_->stats; }

// --- Reader ---------------------------------------------------------------------------------

namespace {

/// One thing for for_each_message to visit, in file order.
struct Item {
  bool is_chunk = false;
  ChunkComp comp = ChunkComp::none;
  u64 offset = 0;  // chunk: of the compressed records; message: of the record's content
  u64 size = 0;    // chunk: compressed records size; message: content length
  u64 uncompressed_size = 0;
};

}  // namespace

struct Reader::Impl {
  std::string path;
  const u8* data = nullptr;
  std::size_t size = 0;
  std::vector<u8> owned;

  Scan scan;
  std::vector<Item> items;
  mutable Decompressor dec;

  Impl() = default;
  Impl(const Impl&) = delete;
  Impl& operator=(const Impl&) = delete;
  ~Impl() = default;

  void open(const std::string& p) {
    path = p;
    const int fd = ::open(p.c_str(), O_RDONLY | O_CLOEXEC);
    if (fd < 0) throw Error(p + ": " + errno_text(errno));
    struct stat st {};
    if (::fstat(fd, &st) != 0) {
      const int e = errno;
      ::close(fd);
      throw Error(p + ": " + errno_text(e));
    }
    // Read, not mapped: a file another process truncates while it is read (the recorder
    // abandoning a file on a full disk) would raise SIGBUS in a mapping; a copy cannot.
    if (S_ISREG(st.st_mode) && st.st_size > 0) owned.reserve(static_cast<std::size_t>(st.st_size));
    std::vector<u8> chunk(1 << 20);
    u8* buf = chunk.data();
    for (;;) {
      const ssize_t r = ::read(fd, buf, chunk.size());
      if (r < 0) {
        if (errno == EINTR) continue;
        const int e = errno;
        ::close(fd);
        throw Error(p + ": read failed at offset " + std::to_string(owned.size()) + ": " + errno_text(e));
      }
      if (r == 0) break;
      owned.insert(owned.end(), buf, buf + r);
    }
    ::close(fd);
    data = owned.data();
    size = owned.size();
  }

  void problem(std::string s) { scan.problems.push_back(std::move(s)); }

  void count_message(const MessageView& m, Statistics& st) {
    if (st.message_count == 0) {
      st.message_start_time = m.log_time;
      st.message_end_time = m.log_time;
    } else {
      st.message_start_time = std::min(st.message_start_time, m.log_time);
      st.message_end_time = std::max(st.message_end_time, m.log_time);
    }
    ++st.message_count;
    ++st.channel_message_counts[m.channel_id];
  }

  /// Decompresses, checks and counts one chunk; a damaged chunk is reported and skipped.
  void chunk(u64 pos, u64 len, Cursor c) {
    ChunkInfo info;
    info.offset = pos;
    info.length = 9 + len;
    info.message_start_time = c.r64();
    info.message_end_time = c.r64();
    info.uncompressed_size = c.r64();
    const u32 ucrc = c.r32();
    info.compression = c.str();
    info.compressed_size = c.r64();
    const u8* recs = c.take(info.compressed_size);

    const std::string where = "Chunk at offset " + std::to_string(pos);
    const ChunkComp comp = chunk_comp(info.compression);
    if (comp == ChunkComp::unknown) {
      problem(where + ": unsupported compression '" + info.compression + "', skipped");
      return;
    }
    std::string err;
    const u8* u = dec.run(comp, recs, info.compressed_size, info.uncompressed_size, err);
    if (u == nullptr) {
      problem(where + ": " + err + ", skipped");
      return;
    }
    const auto usize = static_cast<std::size_t>(info.uncompressed_size);
    if (ucrc != 0) {
      const u32 got = mcap::crc32(0, u, usize);
      if (got != ucrc) {
        char buf[96];
        std::snprintf(buf, sizeof buf, ": uncompressed CRC mismatch (stored 0x%08X, computed 0x%08X), skipped", ucrc, got);
        problem(where + buf);
        return;
      }
    }
    // Walk the records; commit schemas, channels and counts only if the whole chunk is sound.
    std::vector<Schema> new_schemas;
    std::vector<Channel> new_channels;
    Statistics st;
    std::size_t p = 0;
    while (p < usize) {
      const std::size_t left = usize - p;
      if (left < 9) {
        problem(where + ": " + std::to_string(left) + " trailing bytes at offset " + std::to_string(p) +
                " of its records, skipped");
        return;
      }
      const u8 op = u[p];
      const u64 rl = ld64(u + p + 1);
      if (rl > left - 9) {
        problem(where + ": truncated " + record_name(op) + " record at offset " + std::to_string(p) +
                " of its records, skipped");
        return;
      }
      try {
        const u8* content = u + p + 9;
        switch (static_cast<Opcode>(op)) {
          case Opcode::message: count_message(parse_message(content, rl), st); break;
          case Opcode::schema: new_schemas.push_back(parse_schema(Cursor(content, rl))); break;
          case Opcode::channel: new_channels.push_back(parse_channel(Cursor(content, rl))); break;
          default: break;  // not allowed in chunks by the spec; tolerated
        }
      } catch (const Malformed&) {
        problem(where + ": malformed " + record_name(op) + " at offset " + std::to_string(p) + " of its records, skipped");
        return;
      }
      p += 9 + rl;
    }
    for (auto& s : new_schemas) {
      const u16 id = s.id;
      if (id != 0) scan.schemas[id] = std::move(s);
    }
    for (auto& ch : new_channels) {
      const u16 id = ch.id;
      scan.channels[id] = std::move(ch);
    }
    info.message_count = st.message_count;
    Statistics& total = scan.statistics;
    if (st.message_count > 0) {
      if (total.message_count == 0) {
        total.message_start_time = st.message_start_time;
        total.message_end_time = st.message_end_time;
      } else {
        total.message_start_time = std::min(total.message_start_time, st.message_start_time);
        total.message_end_time = std::max(total.message_end_time, st.message_end_time);
      }
      total.message_count += st.message_count;
      for (const auto& [ch, n] : st.channel_message_counts) total.channel_message_counts[ch] += n;
    }
    ++total.chunk_count;
    scan.chunks.push_back(std::move(info));
    items.push_back(Item{true, comp, static_cast<u64>(recs - data), scan.chunks.back().compressed_size,
                         scan.chunks.back().uncompressed_size});
  }

  void attachment(u64 pos, Cursor c) {
    const u8* start = c.p;
    Attachment a;
    a.log_time = c.r64();
    a.create_time = c.r64();
    a.name = c.str();
    a.media_type = c.str();
    const u64 n = c.r64();
    const u8* d = c.take(n);
    a.data.assign(reinterpret_cast<const char*>(d), static_cast<std::size_t>(n));
    const std::size_t covered = static_cast<std::size_t>(c.p - start);
    const u32 stored = c.r32();
    if (stored != 0) {
      const u32 got = mcap::crc32(0, start, covered);
      if (got != stored) {
        char buf[96];
        std::snprintf(buf, sizeof buf, ": CRC mismatch (stored 0x%08X, computed 0x%08X), skipped", stored, got);
        problem("Attachment '" + a.name + "' at offset " + std::to_string(pos) + buf);
        return;
      }
    }
    scan.attachments.push_back(std::move(a));
  }

  /// After Data End: the summary section, the Footer and the closing magic.
  void summary(u64 pos) {
    constexpr u64 kFooterRecord = 9 + 20;
    const u64 left = size - pos;
    if (left == 0) {
      problem("no summary section, Footer or closing magic after Data End (file ends at offset " +
              std::to_string(pos) + ")");
      return;
    }
    if (left < kFooterRecord + kMagic.size() ||
        std::memcmp(data + size - kMagic.size(), kMagic.data(), kMagic.size()) != 0) {
      problem("incomplete summary section after Data End: no Footer and closing magic at the end of the file (" +
              std::to_string(left) + " bytes after offset " + std::to_string(pos) + ")");
      return;
    }
    const u64 fpos = size - kMagic.size() - kFooterRecord;
    if (data[fpos] != static_cast<u8>(Opcode::footer) || ld64(data + fpos + 1) != 20) {
      problem("no Footer record before the closing magic (expected at offset " + std::to_string(fpos) + ")");
      return;
    }
    const u64 summary_start = ld64(data + fpos + 9);
    const u64 summary_offset_start = ld64(data + fpos + 17);
    const u32 summary_crc = ld32(data + fpos + 25);

    // The summary records must tile [pos, fpos) exactly.
    bool offset_start_found = summary_offset_start == 0 || summary_offset_start == fpos;
    u64 p = pos;
    while (p < fpos) {
      if (p == summary_offset_start) offset_start_found = true;
      const u64 l = fpos - p;
      if (l < 9 || ld64(data + p + 1) > l - 9) {
        problem("malformed summary section: " + record_name(data[p]) + " record at offset " + std::to_string(p) +
                " overruns the Footer");
        return;
      }
      const u64 rl = ld64(data + p + 1);
      try {
        if (data[p] == static_cast<u8>(Opcode::schema)) {
          Schema s = parse_schema(Cursor(data + p + 9, rl));
          if (s.id != 0 && scan.schemas.count(s.id) == 0) scan.schemas.emplace(s.id, std::move(s));
        } else if (data[p] == static_cast<u8>(Opcode::channel)) {
          Channel ch = parse_channel(Cursor(data + p + 9, rl));
          if (scan.channels.count(ch.id) == 0) scan.channels.emplace(ch.id, std::move(ch));
        }
      } catch (const Malformed&) {
        problem("malformed " + record_name(data[p]) + " at offset " + std::to_string(p) + " in the summary section");
        return;
      }
      p += 9 + rl;
    }
    if (summary_start == 0) {
      if (fpos != pos) problem("Footer says there is no summary section, but records lie between Data End and it");
      return;  // no summary
    }
    if (summary_start != pos) {
      problem("Footer.summary_start " + std::to_string(summary_start) + " is not the end of Data End (" +
              std::to_string(pos) + ")");
      return;
    }
    if (!offset_start_found) {
      problem("Footer.summary_offset_start " + std::to_string(summary_offset_start) +
              " is not a record boundary of the summary section");
      return;
    }
    if (summary_crc != 0) {
      const u32 got = mcap::crc32(0, data + summary_start, static_cast<std::size_t>(fpos + 25 - summary_start));
      if (got != summary_crc) {
        char buf[112];
        std::snprintf(buf, sizeof buf, "summary CRC mismatch (Footer says 0x%08X, computed 0x%08X)", summary_crc, got);
        problem(buf);
        return;
      }
    }
    scan.has_summary = true;
  }

  void run() {
    scan.file_size = size;
    if (size < kMagic.size() || std::memcmp(data, kMagic.data(), kMagic.size()) != 0) {
      throw Error(path + ": not an MCAP file (no magic at offset 0)");
    }
    const u64 h = kMagic.size();
    if (size - h < 9 || data[h] != static_cast<u8>(Opcode::header)) {
      throw Error(path + ": not an MCAP file (no Header record at offset 8)");
    }
    const u64 hlen = ld64(data + h + 1);
    if (hlen > size - h - 9) {
      throw Error(path + ": truncated Header record at offset 8 (needs " + std::to_string(hlen + 9) +
                  " bytes, file has " + std::to_string(size - h) + ")");
    }
    try {
      Cursor c(data + h + 9, hlen);
      scan.header.profile = c.str();
      scan.header.library = c.str();
    } catch (const Malformed&) {
      throw Error(path + ": malformed Header at offset 8");
    }
    u64 pos = h + 9 + hlen;
    scan.valid_end = pos;

    while (pos < size) {
      const u64 left = size - pos;
      if (left < 9) {
        problem(std::to_string(left) + " trailing bytes at offset " + std::to_string(pos));
        break;
      }
      const u8 op = data[pos];
      const u64 len = ld64(data + pos + 1);
      if (len > left - 9) {
        problem("truncated " + record_name(op) + " record at offset " + std::to_string(pos) + " (needs " +
                (len > std::numeric_limits<u64>::max() - 9 ? std::to_string(len) + "+9" : std::to_string(len + 9)) +
                " bytes, file has " + std::to_string(left) + ")");
        break;
      }
      Cursor c(data + pos + 9, static_cast<std::size_t>(len));
      try {
        switch (static_cast<Opcode>(op)) {
          case Opcode::schema: {
            Schema s = parse_schema(c);
            if (s.id != 0) scan.schemas[s.id] = std::move(s);
            break;
          }
          case Opcode::channel: {
            Channel ch = parse_channel(c);
            const u16 id = ch.id;
            scan.channels[id] = std::move(ch);
            break;
          }
          case Opcode::message: {
            count_message(parse_message(data + pos + 9, len), scan.statistics);
            items.push_back(Item{false, ChunkComp::none, pos + 9, len, 0});
            break;
          }
          case Opcode::chunk: chunk(pos, len, c); break;
          case Opcode::attachment: attachment(pos, c); break;
          case Opcode::metadata: {
            Metadata m;
            m.name = c.str();
            m.entries = c.string_map();
            scan.metadata.push_back(std::move(m));
            break;
          }
          case Opcode::data_end: {
            const u32 stored = c.r32();
            if (stored != 0) {
              const u32 got = mcap::crc32(0, data, static_cast<std::size_t>(pos));
              if (got != stored) {
                char buf[112];
                std::snprintf(buf, sizeof buf, ": data section CRC mismatch (stored 0x%08X, computed 0x%08X)", stored, got);
                problem("Data End at offset " + std::to_string(pos) + buf);
              }
            }
            break;
          }
          default: break;  // indexes, summary records, unknown opcodes: skipped
        }
      } catch (const Malformed&) {
        problem("malformed " + record_name(op) + " at offset " + std::to_string(pos));
        break;
      }
      if (op == static_cast<u8>(Opcode::footer)) {
        // A Footer without Data End: no summary by our definition; the closing magic should follow.
        const u64 after = pos + 9 + len;
        if (size - after != kMagic.size() || std::memcmp(data + after, kMagic.data(), kMagic.size()) != 0) {
          problem("Footer at offset " + std::to_string(pos) + " is not followed by the closing magic");
        }
        break;
      }
      pos += 9 + len;
      scan.valid_end = pos;
      if (op == static_cast<u8>(Opcode::data_end)) {
        summary(pos);
        break;
      }
    }

    Statistics& st = scan.statistics;
    st.schema_count = static_cast<u16>(std::min<std::size_t>(scan.schemas.size(), 0xFFFF));
    st.channel_count = static_cast<u32>(scan.channels.size());
    st.attachment_count = static_cast<u32>(scan.attachments.size());
    st.metadata_count = static_cast<u32>(scan.metadata.size());
  }
};

Reader::Reader(const std::string& path) : impl_(std::make_unique<Impl>()) {
  impl_->open(path);
  impl_->run();
}

Reader::~Reader() = default;

const Scan& Reader::scan() const { return impl_->scan; }

void Reader::for_each_message(const std::function<bool(const MessageView&)>& f) const {
  const Impl& r = *impl_;
  for (const Item& it : r.items) {
    if (!it.is_chunk) {
      if (!f(parse_message(r.data + it.offset, it.size))) return;
      continue;
    }
    std::string err;
    const u8* u = r.dec.run(it.comp, r.data + it.offset, it.size, it.uncompressed_size, err);
    if (u == nullptr) continue;  // checked by the scan; cannot happen on an unchanged mapping
    const auto usize = static_cast<std::size_t>(it.uncompressed_size);
    std::size_t p = 0;
    while (p + 9 <= usize) {
      const u64 rl = ld64(u + p + 1);
      if (rl > usize - p - 9) break;
      if (u[p] == static_cast<u8>(Opcode::message) && rl >= kMessageFixed) {
        if (!f(parse_message(u + p + 9, rl))) return;
      }
      p += 9 + rl;
    }
  }
}

// --- recovery -------------------------------------------------------------------------------

Scan recover(const std::string& in, const std::string& out, WriterOptions options) {
  namespace fs = std::filesystem;
  Reader reader(in);
  const Scan& s = reader.scan();

  std::error_code ec;
  const bool same = in == out || (fs::exists(out, ec) && fs::equivalent(in, out, ec));
  const std::string target = same ? out + ".recover.tmp" : out;

  {
    Writer w(target, std::move(options));
    try {
      for (const auto& [id, schema] : s.schemas) w.add_schema(schema);
      for (const auto& [id, channel] : s.channels) {
        Channel c = channel;
        if (c.schema_id != 0 && s.schemas.count(c.schema_id) == 0) c.schema_id = 0;  // its schema was lost
        w.add_channel(c);
      }
      reader.for_each_message([&](const MessageView& m) {
        if (s.channels.count(m.channel_id) != 0) w.write(m);
        return true;
      });
      for (const auto& m : s.metadata) w.write_metadata(m);
      for (const auto& a : s.attachments) w.write_attachment(a);
      w.close();
    } catch (...) {
      w.abandon();
      if (same) fs::remove(target, ec);
      throw;
    }
  }
  if (same) {
    if (::rename(target.c_str(), out.c_str()) != 0) {
      const int e = errno;
      fs::remove(target, ec);
      throw Error(out + ": cannot rename " + target + " over it: " + errno_text(e));
    }
  }
  return s;
}

}  // namespace nanomrac::mcap
