# nanomrac::dds — Fast DDS entities with a lifecycle and named QoS profiles. Services
# only: the math libraries never see these headers.
add_library(nanomrac_dds STATIC dds.cpp)
add_library(nanomrac::dds ALIAS nanomrac_dds)
target_include_directories(nanomrac_dds PUBLIC ${PROJECT_SOURCE_DIR}/common)
target_compile_definitions(nanomrac_dds PRIVATE NANOMRAC_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
target_link_libraries(nanomrac_dds PUBLIC nanomrac::msgs fastrtps fastcdr)
