# nanomrac::rt — real-time utilities: lock-free SPSC ring and triple buffer (header-only)
# and the one RT bootstrap (Linux).
add_library(nanomrac_rt STATIC rt_bootstrap.cpp)
add_library(nanomrac::rt ALIAS nanomrac_rt)
target_include_directories(nanomrac_rt PUBLIC ${PROJECT_SOURCE_DIR}/common)
find_package(Threads REQUIRED)
target_link_libraries(nanomrac_rt PUBLIC Threads::Threads)
