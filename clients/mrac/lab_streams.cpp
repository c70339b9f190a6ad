// `mrac lab`: the server streams to CSV (samples, estimates), watch, and recording downloads.
#include <unistd.h>

#include <iomanip>
#include <thread>

#include "lab_client.hpp"
#include "terminal.hpp"

namespace nanomrac::cli::labcli {

// Ends a server stream: after the end of run it is cancelled (its status then says so);
// before, its status is the error.
template <typename Reader>
void finish_stream(const char* what, grpc::ClientContext& ctx, Reader& reader, bool ended) {
  if (ended) ctx.TryCancel();
  const grpc::Status st = reader.Finish();
  if (!ended && !st.ok())
    throw Failure{exit_code(st.error_code()), std::string(what) + ": " + code_name(st.error_code()) + ": " +
                                                  st.error_message()};
}

// The sampling rate of run `run_id` as the gateway reports it (its configuration's design.fs):
// the CSVs' t = k / fs, whatever rate the lab runs at.
RunTiming run_timing(Client& cl, std::uint64_t run_id) {
  v1::GetRunRequest req;
  req.set_name(lab::run_name(run_id));
  const auto r = cl.call<v1::GetRunRequest, v1::Run>("GetRun", &v1::Lab::Stub::GetRun, req);
  if (!(r.fs() > 0)) throw Failure{5, r.name() + ": the gateway did not report the run's sampling rate (Run.fs)"};
  RunTiming t{r.fs(), 0};
  try {
    t.samples = lab::from_proto(r.spec(), "spec").samples(t.fs);
  } catch (const std::exception&) {
    t.samples = 0;  // no progress, the data all the same
  }
  return t;
}

// x, y, z: 0, 1, 2 (the option's check keeps the rest out).
std::uint32_t axis_number(const std::string& a) { return a == "y" ? 1 : a == "z" ? 2 : 0; }

int samples_csv(Client& cl, const LabCommand& c, std::ostream& out, std::ostream& err) {
  if (c.csv.empty()) throw Failure{2, "samples: --csv FILE is required"};
  std::ofstream f(c.csv);
  if (!f) throw Failure{2, "--csv " + c.csv + ": cannot open the file for writing"};
  v1::StreamSamplesRequest req;
  req.set_run(c.run_name);
  req.set_decimate(c.decimate);
  req.set_axis(axis_number(c.axis));
  grpc::ClientContext ctx;
  cl.prepare(ctx, 0);
  auto reader = cl.stub().StreamSamples(&ctx, req);
  f << "k,t_s,r_um,y_m_um,y_um,u_v\n" << std::setprecision(17);
  v1::SampleBatch b;
  std::uint64_t n = 0, gaps = 0, lost = 0, total = 0;  // total: the run's samples (0: until stopped, or unknown)
  double fs = 0;  // the run's, from its first batch
  bool ended = false;
  ProgressBar bar("samples");
  while (reader->Read(&b)) {
    if (fs == 0 && b.run_id() != 0) {
      const RunTiming t = run_timing(cl, b.run_id());
      fs = t.fs;
      total = t.samples;
    }
    if (b.has_gap()) {
      ++gaps;
      lost += b.gap().samples();
      err << "samples: gap of " << b.gap().samples() << " samples from k = " << b.gap().from_k() << " ("
          << b.gap().cause() << ")\n";
    }
    for (int i = 0; i < b.r_size(); ++i) {
      const std::uint64_t k = b.first_k() + static_cast<std::uint64_t>(i) * b.stride();
      f << k << ',' << static_cast<double>(k) / fs << ',' << b.r(i) << ',' << b.y_m(i) << ',' << b.y(i) << ',' << b.u(i)
        << '\n';
      ++n;
    }
    if (total > 0 && b.r_size() > 0)
      bar.update(static_cast<std::size_t>(std::min<std::uint64_t>(b.first_k() + static_cast<std::uint64_t>(b.r_size()) * b.stride(), total)),
                 static_cast<std::size_t>(total));
    if (b.end_of_run()) {
      ended = true;
      break;
    }
  }
  finish_stream("StreamSamples", ctx, *reader, ended);
  out << "samples: " << n << " written to " << c.csv << " (run " << b.run_id() << ", decimate " << c.decimate
      << "), gaps " << gaps << " (" << lost << " samples lost)\n";
  return 0;
}

int estimates_csv(Client& cl, const LabCommand& c, std::ostream& out) {
  if (c.csv.empty()) throw Failure{2, "estimates: --csv FILE is required"};
  std::ofstream f(c.csv);
  if (!f) throw Failure{2, "--csv " + c.csv + ": cannot open the file for writing"};
  v1::StreamEstimatesRequest req;
  req.set_run(c.run_name);
  req.set_axis(axis_number(c.axis));
  grpc::ClientContext ctx;
  cl.prepare(ctx, 0);
  auto reader = cl.stub().StreamEstimates(&ctx, req);
  f << "k,t_s,b0,a1,a0,normalised_error\n" << std::setprecision(17);
  v1::EstimateEvent e;
  std::uint64_t n = 0, gaps = 0, total = 0;  // total: the run's samples (0: until stopped, or unknown)
  double fs = 0;  // the run's, from its first event
  bool ended = false;
  ProgressBar bar("estimates");
  while (reader->Read(&e)) {
    if (fs == 0 && e.run_id() != 0) {
      const RunTiming t = run_timing(cl, e.run_id());
      fs = t.fs;
      total = t.samples;
    }
    if (e.has_gap()) ++gaps;
    if (e.has_estimate()) {
      const auto& x = e.estimate();
      f << x.k() << ',' << static_cast<double>(x.k()) / fs << ',' << x.b0() << ',' << x.a1() << ',' << x.a0() << ','
        << x.normalised_error() << '\n';
      ++n;
      if (total > 0) {
        char b0[48];
        std::snprintf(b0, sizeof b0, "b0 %.4g", x.b0());
        bar.update(static_cast<std::size_t>(std::min<std::uint64_t>(x.k(), total)), static_cast<std::size_t>(total), b0);
      }
    }
    if (e.end_of_run()) {
      ended = true;
      break;
    }
  }
  finish_stream("StreamEstimates", ctx, *reader, ended);
  out << "estimates: " << n << " written to " << c.csv << ", gaps " << gaps << "\n";
  return 0;
}

int watch(Client& cl, const LabCommand& c, std::ostream& out) {
  v1::WatchStatusRequest req;
  req.set_period_ms(c.period_ms);
  grpc::ClientContext ctx;
  cl.prepare(ctx, 0);
  auto reader = cl.stub().WatchStatus(&ctx, req);
  const bool tty = ::isatty(STDOUT_FILENO) != 0;
  v1::StageStatus s;
  unsigned n = 0;
  while (reader->Read(&s)) {
    std::ostringstream frame;
    print_status(frame, s);
    if (tty) out << "\033[H\033[J" << "mrac lab watch — " << cl.server() << " (Ctrl-C to stop)\n";
    out << frame.str() << (tty ? "" : "--\n") << std::flush;
    if (c.count && ++n >= c.count) {
      ctx.TryCancel();
      break;
    }
  }
  const grpc::Status st = reader->Finish();
  if (!st.ok() && st.error_code() != grpc::StatusCode::CANCELLED)
    throw Failure{exit_code(st.error_code()), std::string("WatchStatus: ") + code_name(st.error_code()) + ": " +
                                                  st.error_message()};
  return 0;
}

// Downloads a recording into `path` through a temporary file beside it, renamed once every
// byte the gateway announced has arrived (a failed download leaves nothing at `path`).
int download(Client& cl, const LabCommand& c, std::ostream& out) {
  v1::DownloadRecordingRequest req;
  req.set_name(c.recording.rfind("recordings/", 0) == 0 ? c.recording : "recordings/" + c.recording);
  const std::string path = !c.output.empty() ? c.output : req.name().substr(std::string("recordings/").size());
  const std::string tmp = path + ".part-" + std::to_string(::getpid());
  struct Remove {
    std::string p;
    bool keep = false;
    ~Remove() {
      if (!keep) std::remove(p.c_str());
    }
  } cleanup{tmp};
  std::ofstream f(tmp, std::ios::binary | std::ios::trunc);
  if (!f) throw Failure{2, "-o " + path + ": cannot write " + tmp};
  grpc::ClientContext ctx;
  cl.prepare(ctx, 0);
  auto reader = cl.stub().DownloadRecording(&ctx, req);
  v1::RecordingChunk ch;
  std::uint64_t got = 0, total = 0;
  bool last = false, first = true;
  while (!last && reader->Read(&ch)) {
    if (first) total = ch.total_size();
    first = false;
    if (ch.offset() != got || ch.total_size() != total) {
      ctx.TryCancel();
      (void)reader->Finish();
      throw Failure{1, "DownloadRecording: chunk at offset " + std::to_string(ch.offset()) + " where " +
                           std::to_string(got) + " was expected"};
    }
    f.write(ch.data().data(), static_cast<std::streamsize>(ch.data().size()));
    got += ch.data().size();
    last = ch.last();
  }
  if (last) ctx.TryCancel();
  const grpc::Status st = reader->Finish();
  if (!last && !st.ok())
    throw Failure{exit_code(st.error_code()),
                  std::string("DownloadRecording: ") + code_name(st.error_code()) + ": " + st.error_message()};
  f.flush();
  f.close();
  if (!f) throw Failure{1, tmp + ": write failed (disk full?)"};
  std::error_code ec;
  const auto size = std::filesystem::file_size(tmp, ec);
  if (!last || got != total || ec || size != total)
    throw Failure{1, "DownloadRecording: " + std::to_string(ec ? got : size) + " bytes of " + std::to_string(total) +
                         " received: " + path + " not written"};
  if (std::rename(tmp.c_str(), path.c_str()) != 0)
    throw Failure{1, "-o " + path + ": cannot rename " + tmp + ": " + std::strerror(errno)};
  cleanup.keep = true;
  if (c.json) out << "{\"name\": \"" << req.name() << "\", \"path\": \"" << path << "\", \"bytes\": " << total << "}\n";
  else out << req.name() << ": " << total << " bytes written to " << path << "\n";
  return 0;
}

}  // namespace nanomrac::cli::labcli
