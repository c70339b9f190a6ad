// The MCAP reader: scans damaged or truncated files, and recovery (mcap.hpp;
// https://mcap.dev/spec).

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

  void open(const std::string& p, std::uint64_t max_bytes) {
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
    if (S_ISREG(st.st_mode) && st.st_size > 0)
      owned.reserve(static_cast<std::size_t>(std::min<std::uint64_t>(static_cast<std::uint64_t>(st.st_size), max_bytes)));
    std::vector<u8> chunk(1 << 20);
    u8* buf = chunk.data();
    while (owned.size() < max_bytes) {
      const ssize_t r = ::read(fd, buf, static_cast<std::size_t>(std::min<std::uint64_t>(chunk.size(), max_bytes - owned.size())));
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

Reader::Reader(const std::string& path, std::uint64_t max_bytes) : impl_(std::make_unique<Impl>()) {
  impl_->open(path, max_bytes);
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
