# The MCAP container: record bytes against the specification, round trips, truncation,
# corruption, crash safety (flush interval) and I/O errors.
include(GoogleTest)
add_executable(nanomrac_mcap_tests test_mcap.cpp)
target_link_libraries(nanomrac_mcap_tests PRIVATE nanomrac::mcap GTest::gtest_main)
gtest_discover_tests(nanomrac_mcap_tests DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 120)
