# nanomrac::config — the services' YAML configuration (yaml-cpp), shared with mrac sim.
# Below sim: sim::from_config maps a configuration to an offline run, not the reverse.
add_library(nanomrac_config STATIC service_config.cpp fields.cpp yaml_file.cpp)
add_library(nanomrac::config ALIAS nanomrac_config)
target_link_libraries(nanomrac_config PUBLIC nanomrac::loop nanomrac::estimation nanomrac::twin nanomrac::rt yaml-cpp)
