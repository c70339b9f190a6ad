#pragma once
// The MCAP wire format's pieces shared by the writer (mcap_writer.cpp), the reader
// (mcap_reader.cpp) and the record builders (mcap.cpp): little-endian loads and stores, CRC-32
// tables, record framing, the summary's index records, the parsing cursor, and the chunk
// decompressors (https://mcap.dev/spec). Internal to nanomrac::mcap, not installed.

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

#include <map>
#include <string>
#include <string_view>

#include "mcap/mcap.hpp"

namespace nanomrac::mcap::wire {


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
inline constexpr CrcTables kCrc = make_crc_tables();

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
inline u32 len32(std::size_t n, const char* what) {
  if (n > std::numeric_limits<u32>::max()) {
    throw std::length_error(std::string("mcap: ") + what + " longer than 4 GiB");
  }
  return static_cast<u32>(n);
}
inline void put_str(std::string& b, std::string_view s) {
  put32(b, len32(s.size(), "string"));
  b.append(s);
}
inline void put_map(std::string& b, const std::map<std::string, std::string>& m) {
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

inline void put_chunk_index(std::string& b, const ChunkIndexEntry& c, std::string_view compression) {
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
inline void put_attachment_index(std::string& b, const AttachmentIndexEntry& a) {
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
inline void put_metadata_index(std::string& b, const MetadataIndexEntry& m) {
  const auto at = begin(b, Opcode::metadata_index);
  put64(b, m.offset);
  put64(b, m.length);
  put_str(b, m.name);
  end(b, at);
}
inline void put_summary_offset(std::string& b, Opcode group, u64 start, u64 length) {
  const auto at = begin(b, Opcode::summary_offset);
  put8(b, static_cast<u8>(group));
  put64(b, start);
  put64(b, length);
  end(b, at);
}

inline std::string record_name(u8 op) {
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

inline std::string errno_text(int e) { return std::strerror(e); }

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

inline Schema parse_schema(Cursor c) {
  Schema s;
  s.id = c.r16();
  s.name = c.str();
  s.encoding = c.str();
  s.data = c.bytes32();
  return s;
}
inline Channel parse_channel(Cursor c) {
  Channel ch;
  ch.id = c.r16();
  ch.schema_id = c.r16();
  ch.topic = c.str();
  ch.message_encoding = c.str();
  ch.metadata = c.string_map();
  return ch;
}
inline constexpr std::size_t kMessageFixed = 2 + 4 + 8 + 8;
inline MessageView parse_message(const u8* content, u64 len) {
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
inline ChunkComp chunk_comp(std::string_view name) {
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

}  // namespace nanomrac::mcap::wire
