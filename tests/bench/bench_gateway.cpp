// Gateway benchmarks (docs/benchmarks.md): prints numbers, asserts nothing. Against a
// running gateway (tests/bench/gateway_bench.sh starts one):
//   bench_gateway unary N                  N GetStatus calls over TLS + token: p50, p99, max
//   bench_gateway streams CLIENTS SECONDS  CLIENTS full-rate sample streams of the next run
//   bench_gateway first-sample N           StartRun -> first batch received, N short runs
// Server, CA and token from NANOMRAC_SERVER, NANOMRAC_CA, NANOMRAC_TOKEN_FILE (an operator's
// or admin's token for the runs); GATEWAY_PID (optional) for the gateway's CPU time.
#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <unistd.h>

#include <grpcpp/grpcpp.h>

#include "nanomrac/lab/v1/lab.grpc.pb.h"

namespace v1 = nanomrac::lab::v1;
using Clock = std::chrono::steady_clock;

namespace {
std::string slurp(const char* env) {
  const char* p = std::getenv(env);
  if (!p) {
    std::cerr << "bench_gateway: set " << env << "\n";
    std::exit(2);
  }
  std::ifstream f(p);
  std::stringstream ss;
  ss << f.rdbuf();
  std::string s = ss.str();
  while (!s.empty() && (s.back() == '\n' || s.back() == ' ')) s.pop_back();
  return s;
}

std::string token;

std::unique_ptr<v1::Lab::Stub> stub() {
  grpc::SslCredentialsOptions o;
  o.pem_root_certs = slurp("NANOMRAC_CA");
  grpc::ChannelArguments args;
  args.SetMaxReceiveMessageSize(64 << 20);
  return v1::Lab::NewStub(grpc::CreateCustomChannel(std::getenv("NANOMRAC_SERVER"), grpc::SslCredentials(o), args));
}

void auth(grpc::ClientContext& c) { c.AddMetadata("authorization", "Bearer " + token); }

double cpu_s(const char* pid) {
  if (!pid) return -1;
  std::ifstream f(std::string("/proc/") + pid + "/stat");
  std::string s((std::istreambuf_iterator<char>(f)), {});
  const auto r = s.rfind(')');
  std::istringstream is(s.substr(r + 2));
  std::string x;
  unsigned long long ut = 0, st = 0;
  for (int i = 3; i <= 15; ++i) {
    is >> x;
    if (i == 14) ut = std::stoull(x);
    if (i == 15) st = std::stoull(x);
  }
  return static_cast<double>(ut + st) / static_cast<double>(::sysconf(_SC_CLK_TCK));
}

double pct(std::vector<double> v, double p) {
  std::sort(v.begin(), v.end());
  return v[static_cast<std::size_t>(p * static_cast<double>(v.size() - 1))];
}

std::string lease(v1::Lab::Stub& s) {
  grpc::ClientContext c;
  auth(c);
  v1::AcquireLeaseRequest r;
  r.set_ttl_s(3600);
  v1::Lease l;
  const auto st = s.AcquireLease(&c, r, &l);
  if (!st.ok()) {
    std::cerr << "bench_gateway: AcquireLease: " << st.error_message() << "\n";
    std::exit(1);
  }
  return l.lease_id();
}

bool start(v1::Lab::Stub& s, double duration, std::string& name) {
  grpc::ClientContext c;
  auth(c);
  v1::StartRunRequest r;
  r.mutable_spec()->set_preset("stationary-1");
  r.mutable_spec()->set_duration_s(duration);
  v1::Run run;
  const auto st = s.StartRun(&c, r, &run);
  if (!st.ok()) std::cerr << "bench_gateway: StartRun: " << st.error_message() << "\n";
  name = run.name();
  return st.ok();
}

void wait_inactive(v1::Lab::Stub& s) {
  for (;;) {
    grpc::ClientContext c;
    auth(c);
    v1::StageStatus st;
    if (s.GetStatus(&c, {}, &st).ok() && !st.run_active()) return;
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
}
}  // namespace

int main(int argc, char** argv) {
  if (argc < 3) {
    std::cerr << "usage: bench_gateway unary N | streams CLIENTS SECONDS | first-sample N\n";
    return 2;
  }
  token = slurp("NANOMRAC_TOKEN_FILE");
  const std::string mode = argv[1];
  auto s = stub();
  if (mode == "unary") {
    const int n = std::atoi(argv[2]);
    std::vector<double> us;
    for (int i = 0; i < n + 100; ++i) {
      grpc::ClientContext c;
      auth(c);
      v1::StageStatus st;
      const auto t0 = Clock::now();
      if (!s->GetStatus(&c, {}, &st).ok()) return 1;
      if (i >= 100) us.push_back(std::chrono::duration<double, std::micro>(Clock::now() - t0).count());
    }
    std::printf("unary GetStatus over TLS + token, %d calls: p50 %.0f us, p99 %.0f us, max %.0f us\n", n, pct(us, 0.5),
                pct(us, 0.99), *std::max_element(us.begin(), us.end()));
    return 0;
  }
  if (mode == "streams") {
    const int clients = std::atoi(argv[2]);
    const double seconds = argc > 3 ? std::atof(argv[3]) : 60.0;
    lease(*s);
    std::vector<std::thread> th;
    std::vector<std::uint64_t> got(clients), lost(clients), gaps(clients);
    std::vector<char> ended(clients);
    std::atomic<int> open{0};
    std::vector<std::unique_ptr<v1::Lab::Stub>> stubs;
    for (int i = 0; i < clients; ++i) stubs.push_back(stub());
    for (int i = 0; i < clients; ++i)
      th.emplace_back([&, i] {
        grpc::ClientContext c;
        auth(c);
        v1::StreamSamplesRequest r;  // the next run, full rate
        auto rd = stubs[i]->StreamSamples(&c, r);
        open.fetch_add(1);
        v1::SampleBatch b;
        while (rd->Read(&b)) {
          got[i] += static_cast<std::uint64_t>(b.r_size());
          if (b.has_gap()) {
            ++gaps[i];
            lost[i] += b.gap().samples();
          }
          if (b.end_of_run()) {
            ended[i] = 1;
            c.TryCancel();
            break;
          }
        }
        rd->Finish();
      });
    while (open.load() < clients) std::this_thread::sleep_for(std::chrono::milliseconds(10));
    std::this_thread::sleep_for(std::chrono::milliseconds(500));
    const char* pid = std::getenv("GATEWAY_PID");
    const double c0 = cpu_s(pid);
    const auto t0 = Clock::now();
    std::string name;
    if (!start(*s, seconds, name)) return 1;
    for (auto& t : th) t.join();
    const double wall = std::chrono::duration<double>(Clock::now() - t0).count();
    const double cpu = cpu_s(pid) - c0;
    std::uint64_t all = 0, all_lost = 0, all_gaps = 0;
    for (int i = 0; i < clients; ++i) all += got[i], all_lost += lost[i], all_gaps += gaps[i];
    grpc::ClientContext c;
    auth(c);
    v1::GetRunRequest gr;
    gr.set_name(name);
    v1::Run run;
    s->GetRun(&c, gr, &run);
    std::printf("%d clients, full rate, %s %.0f s realtime: samples per client %llu (run: %llu), lost %llu in %llu gaps, "
                "ring drops %llu, overruns %llu; gateway CPU %.1f %% of a core over %.1f s\n",
                clients, name.c_str(), seconds, static_cast<unsigned long long>(all / clients),
                static_cast<unsigned long long>(run.summary().samples()), static_cast<unsigned long long>(all_lost),
                static_cast<unsigned long long>(all_gaps), static_cast<unsigned long long>(run.summary().ring_drops()),
                static_cast<unsigned long long>(run.summary().overruns()), pid ? 100.0 * cpu / wall : -1.0, wall);
    return 0;
  }
  if (mode == "first-sample") {
    const int n = std::atoi(argv[2]);
    lease(*s);
    std::vector<double> ms;
    for (int i = 0; i < n; ++i) {
      wait_inactive(*s);
      auto s2 = stub();
      grpc::ClientContext c;
      auth(c);
      v1::StreamSamplesRequest r;
      auto rd = s2->StreamSamples(&c, r);
      std::this_thread::sleep_for(std::chrono::milliseconds(200));
      const auto t0 = Clock::now();
      std::string name;
      if (!start(*s, 0.3, name)) return 1;
      v1::SampleBatch b;
      if (rd->Read(&b)) ms.push_back(std::chrono::duration<double, std::milli>(Clock::now() - t0).count());
      c.TryCancel();
      rd->Finish();
    }
    std::printf("StartRun call -> first sample batch streamed, %d runs: p50 %.1f ms, max %.1f ms\n", n, pct(ms, 0.5),
                *std::max_element(ms.begin(), ms.end()));
    return 0;
  }
  std::cerr << "bench_gateway: unknown mode " << mode << "\n";
  return 2;
}
