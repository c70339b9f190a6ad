# The services: one folder, one executable each — a thin process shell (main.cpp) around
# a node object that tests can drive in-process.
add_library(nanomrac_service_common INTERFACE)
target_include_directories(nanomrac_service_common INTERFACE ${CMAKE_CURRENT_SOURCE_DIR}/common)
target_link_libraries(nanomrac_service_common INTERFACE nanomrac::config nanomrac::sim nanomrac::convert nanomrac::dds nanomrac::health spdlog::spdlog
                      CLI11::CLI11)

add_executable(mrac-plant plant/main.cpp plant/plant_node.cpp)
target_link_libraries(mrac-plant PRIVATE nanomrac_service_common)

add_executable(mrac-estimator estimator/main.cpp estimator/estimator_node.cpp)
target_link_libraries(mrac-estimator PRIVATE nanomrac_service_common)

add_library(mrac_loop_lib STATIC loop/daq.cpp loop/run_engine.cpp loop/loop_node.cpp)
target_include_directories(mrac_loop_lib PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/loop)
target_link_libraries(mrac_loop_lib PUBLIC nanomrac_service_common)
add_executable(mrac-loop loop/main.cpp)
target_link_libraries(mrac-loop PRIVATE mrac_loop_lib)

# mrac-gateway: the gRPC lab API. gRPC headers stay in this folder (and mrac lab).
find_package(OpenSSL REQUIRED)
add_library(mrac_gateway_lib STATIC gateway/auth.cpp gateway/lease.cpp gateway/stage_link.cpp gateway/lab_service.cpp gateway/lab_service_config.cpp gateway/lab_service_runs.cpp gateway/lab_service_book.cpp gateway/run_book.cpp
            gateway/lab_service_recordings.cpp
            gateway/recordings.cpp gateway/heavy_work.cpp gateway/stream_pump.cpp
            gateway/web_panel.cpp gateway/web_server.cpp gateway/foxglove.cpp ${CMAKE_CURRENT_BINARY_DIR}/web_assets.cpp)
target_include_directories(mrac_gateway_lib PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/gateway)
target_link_libraries(mrac_gateway_lib PUBLIC nanomrac_service_common nanomrac::rt nanomrac::lab nanomrac::mcap OpenSSL::Crypto)
# The web panel (gateway/web_panel.hpp): HTTPS and WebSockets on Debian's websocketpp and
# standalone asio (header-only; websocketpp 0.8 is C++17 code: web_server.cpp alone is built
# as C++17), its page, script and style embedded at build time (nothing from the internet).
find_path(WEBSOCKETPP_INCLUDE_DIR websocketpp/server.hpp REQUIRED)
find_path(ASIO_INCLUDE_DIR asio.hpp REQUIRED)
set_source_files_properties(gateway/web_server.cpp PROPERTIES COMPILE_OPTIONS "-std=c++17")
file(GLOB web_files CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/gateway/web/*)
add_custom_command(OUTPUT ${CMAKE_CURRENT_BINARY_DIR}/web_assets.cpp
                   COMMAND ${CMAKE_COMMAND} -DOUT=${CMAKE_CURRENT_BINARY_DIR}/web_assets.cpp -DNAMESPACE=nanomrac::gateway::web
                           -DBASE=${CMAKE_CURRENT_SOURCE_DIR}/gateway/web -P ${PROJECT_SOURCE_DIR}/cmake/embed_files.cmake
                   DEPENDS ${web_files} ${PROJECT_SOURCE_DIR}/cmake/embed_files.cmake
                   COMMENT "Embedding the web panel's files" VERBATIM)
target_include_directories(mrac_gateway_lib PRIVATE ${WEBSOCKETPP_INCLUDE_DIR} ${ASIO_INCLUDE_DIR})
target_link_libraries(mrac_gateway_lib PRIVATE OpenSSL::SSL)
add_executable(mrac-gateway gateway/main.cpp)
target_link_libraries(mrac-gateway PRIVATE mrac_gateway_lib gRPC::grpc++_reflection)

# mrac-recorder: every topic into MCAP (common/mcap), the wire bytes as they came.
add_library(mrac_recorder_lib STATIC recorder/raw_type.cpp recorder/intake.cpp recorder/recording_file.cpp recorder/recorder.cpp)
target_include_directories(mrac_recorder_lib PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/recorder)
target_link_libraries(mrac_recorder_lib PUBLIC nanomrac_service_common nanomrac::mcap nanomrac::dds_json nanomrac::idl_text)
target_compile_definitions(mrac_recorder_lib PRIVATE NANOMRAC_VERSION="${PROJECT_VERSION}")
add_executable(mrac-recorder recorder/main.cpp)
target_link_libraries(mrac-recorder PRIVATE mrac_recorder_lib)
# The gateway's Foxglove bridge reads every topic with the recorder's intake (raw bytes).
target_link_libraries(mrac_gateway_lib PRIVATE mrac_recorder_lib)
