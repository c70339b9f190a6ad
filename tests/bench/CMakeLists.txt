# Benchmarks print numbers; they are not tests (see docs/benchmarks.md).
find_package(benchmark REQUIRED)
add_executable(bench_control bench_control.cpp)
target_link_libraries(bench_control PRIVATE nanomrac::control benchmark::benchmark benchmark::benchmark_main)
