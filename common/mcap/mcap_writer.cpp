// The MCAP writer: chunked, compressed, crash-safe (mcap.hpp; https://mcap.dev/spec).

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

}  // namespace nanomrac::mcap
