# nanomrac::dds — Fast DDS entities with a lifecycle and named QoS profiles, the command
# client, and the message <-> domain conversions. Services and clients only: the math
# libraries never see these headers.
add_library(nanomrac_dds STATIC dds.cpp command_client.cpp security.cpp identity.cpp)
add_library(nanomrac::dds ALIAS nanomrac_dds)
target_include_directories(nanomrac_dds PUBLIC ${PROJECT_SOURCE_DIR}/common)
target_compile_definitions(nanomrac_dds PRIVATE NANOMRAC_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
find_package(OpenSSL REQUIRED)
target_link_libraries(nanomrac_dds PUBLIC nanomrac::msgs fastrtps fastcdr PRIVATE OpenSSL::Crypto)

add_library(nanomrac_convert STATIC convert.cpp)
add_library(nanomrac::convert ALIAS nanomrac_convert)
target_link_libraries(nanomrac_convert PUBLIC nanomrac::msgs nanomrac::config nanomrac::loop PRIVATE nlohmann_json::nlohmann_json)

# nanomrac::dds_json — the wire bytes (encapsulation + CDR) of every IDL type as JSON and
# CSV, and back (mrac record export, tests, tools).
add_library(nanomrac_dds_json STATIC json.cpp)
add_library(nanomrac::dds_json ALIAS nanomrac_dds_json)
target_include_directories(nanomrac_dds_json PUBLIC ${PROJECT_SOURCE_DIR}/common)
target_link_libraries(nanomrac_dds_json PUBLIC nanomrac::msgs nlohmann_json::nlohmann_json fastcdr fastrtps)
