# Benchmarks print numbers; they are not tests (see docs/benchmarks.md).
find_package(benchmark REQUIRED)
add_executable(bench_control bench_control.cpp)
target_link_libraries(bench_control PRIVATE nanomrac::control benchmark::benchmark benchmark::benchmark_main)
add_executable(bench_adaptive bench_adaptive.cpp)
target_link_libraries(bench_adaptive PRIVATE nanomrac::sim benchmark::benchmark benchmark::benchmark_main)
add_executable(twin_gain_curve twin_gain_curve.cpp)
target_link_libraries(twin_gain_curve PRIVATE nanomrac::twin)
