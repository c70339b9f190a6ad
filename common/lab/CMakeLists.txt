# nanomrac::lab — the lab API's messages (idl/nanomrac/lab/v1/lab.proto) and the domain
# objects: configuration, run spec, design report, request checks. Protobuf only (no
# gRPC, no DDS): the gateway and `mrac lab` share it.
add_library(nanomrac_lab STATIC convert.cpp)
add_library(nanomrac::lab ALIAS nanomrac_lab)
target_include_directories(nanomrac_lab PUBLIC ${PROJECT_SOURCE_DIR}/common)
target_link_libraries(nanomrac_lab PUBLIC nanomrac::lab_proto nanomrac::config nanomrac::design nanomrac::loop)
