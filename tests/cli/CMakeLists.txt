# Runs the real `mrac` binary (and the services' binaries for input validation) and checks
# their output and exit codes.
add_executable(nanomrac_cli_tests test_mrac_design.cpp test_mrac_sim.cpp test_mrac_scan.cpp test_mrac_ident.cpp test_validation.cpp)
target_link_libraries(nanomrac_cli_tests PRIVATE nlohmann_json::nlohmann_json GTest::gtest_main)
target_include_directories(nanomrac_cli_tests PRIVATE ${PROJECT_SOURCE_DIR}/tests)
target_compile_definitions(nanomrac_cli_tests PRIVATE MRAC_BIN="$<TARGET_FILE:mrac>"
                           NANOMRAC_BIN_DIR="${CMAKE_RUNTIME_OUTPUT_DIRECTORY}"
                           NANOMRAC_BAD_YAML="${PROJECT_SOURCE_DIR}/tests/support/bad_yaml.json"
                           NANOMRAC_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
add_dependencies(nanomrac_cli_tests mrac mrac-loop mrac-estimator mrac-plant mrac-recorder mrac-gateway)
nanomrac_checked(nanomrac_cli_tests ${NANOMRAC_CHECKED})
gtest_discover_tests(nanomrac_cli_tests DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 120 ${NANOMRAC_CHECKED_PROPERTIES})

# The parts of mrac that need a stack, tested on messages and files built in the test
# (mrac lab's views and exit codes, mrac report on a recording written here).
add_executable(nanomrac_cli_unit_tests test_mrac_units.cpp test_mrac_help.cpp)
target_link_libraries(nanomrac_cli_unit_tests PRIVATE mrac_cli_lib GTest::gtest_main)
target_include_directories(nanomrac_cli_unit_tests PRIVATE ${PROJECT_SOURCE_DIR}/tests)
target_compile_definitions(nanomrac_cli_unit_tests PRIVATE MRAC_BIN="$<TARGET_FILE:mrac>")
add_dependencies(nanomrac_cli_unit_tests mrac)
nanomrac_checked(nanomrac_cli_unit_tests ${NANOMRAC_CHECKED})
gtest_discover_tests(nanomrac_cli_unit_tests DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 120 ${NANOMRAC_CHECKED_PROPERTIES})
