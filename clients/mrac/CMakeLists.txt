# mrac — the command-line tool: local design (`mrac design`), offline simulation (`mrac
# sim`), the services driven over DDS (`mrac ctl`), the lab through the gateway (`mrac lab`),
# recordings (`mrac record`, `mrac report`, `mrac replay`), `mrac health` and `mrac stack`
# (the machine's DDS domain leases). Same control
# code as the services.
add_library(mrac_cli_lib STATIC
  design_command.cpp
  design_config.cpp
  sim_command.cpp
  ident_command.cpp
  cli_help.cpp
  ctl_command.cpp
  lab_command.cpp
  lab_stage.cpp
  lab_streams.cpp
  lab_book.cpp
  estimator_flags.cpp
  figures.cpp
  recording.cpp
  record_command.cpp
  health_command.cpp
  config_command.cpp
  stack_command.cpp
  scan_command.cpp
  readiness.cpp
  gnuplot.cpp
  terminal.cpp
)
target_include_directories(mrac_cli_lib PUBLIC ${CMAKE_CURRENT_SOURCE_DIR} ${PROJECT_SOURCE_DIR}/common)
target_link_libraries(mrac_cli_lib PUBLIC nanomrac::control nanomrac::design nanomrac::sim nanomrac::config nanomrac::convert nanomrac::dds nanomrac::lab nanomrac::mcap nanomrac::dds_json nanomrac::idl_text nanomrac::health nanomrac::stack nlohmann_json::nlohmann_json yaml-cpp CLI11::CLI11)

add_executable(mrac main.cpp)
target_link_libraries(mrac PRIVATE mrac_cli_lib)
