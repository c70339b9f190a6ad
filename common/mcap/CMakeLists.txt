# nanomrac::mcap — the MCAP container (https://mcap.dev/spec): a chunked, crash-safe
# writer, a reader that scans damaged or truncated files, and recovery. Plain bytes only
# (no DDS); zstd and lz4 (frame format) compression.
find_package(PkgConfig REQUIRED)
pkg_check_modules(ZSTD REQUIRED IMPORTED_TARGET libzstd)
pkg_check_modules(LZ4 REQUIRED IMPORTED_TARGET liblz4)

add_library(nanomrac_mcap STATIC mcap.cpp mcap_writer.cpp mcap_reader.cpp)
add_library(nanomrac::mcap ALIAS nanomrac_mcap)
target_include_directories(nanomrac_mcap PUBLIC ${PROJECT_SOURCE_DIR}/common)
target_link_libraries(nanomrac_mcap PRIVATE PkgConfig::ZSTD PkgConfig::LZ4)
