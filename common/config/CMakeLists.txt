# nanomrac::config — the services' YAML configuration (yaml-cpp), shared with mrac sim.
add_library(nanomrac_config STATIC service_config.cpp fields.cpp yaml_file.cpp)
add_library(nanomrac::config ALIAS nanomrac_config)
target_link_libraries(nanomrac_config PUBLIC nanomrac::sim nanomrac::loop nanomrac::rt yaml-cpp)
