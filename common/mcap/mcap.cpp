// MCAP: the public helpers and the record builders, written from https://mcap.dev/spec (see
// mcap.hpp; the writer in mcap_writer.cpp, the reader and recovery in mcap_reader.cpp).

#include "mcap/mcap.hpp"
#include "mcap/wire.hpp"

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
using namespace wire;  // NOLINT: this library's own internals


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

}  // namespace nanomrac::mcap
