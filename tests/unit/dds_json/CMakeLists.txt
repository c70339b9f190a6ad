# dds/json.hpp: the wire bytes of every IDL type as JSON and CSV (checked against
# idl/nanomrac.idl and common/dds/topics.hpp, read from the source tree).
include(GoogleTest)
add_executable(nanomrac_dds_json_tests test_dds_json.cpp)
target_link_libraries(nanomrac_dds_json_tests PRIVATE nanomrac::dds_json GTest::gtest_main)
target_compile_definitions(nanomrac_dds_json_tests PRIVATE NANOMRAC_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
gtest_discover_tests(nanomrac_dds_json_tests DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 120)
