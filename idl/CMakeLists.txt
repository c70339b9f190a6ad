# DDS types: fastddsgen at build time into the build tree (-replace, or stale code stays).
set(NANOMRAC_IDL ${CMAKE_CURRENT_SOURCE_DIR}/nanomrac.idl)
set(GEN_DIR ${CMAKE_BINARY_DIR}/generated/idl)
set(GEN_SOURCES ${GEN_DIR}/nanomrac.cxx ${GEN_DIR}/nanomracPubSubTypes.cxx)
set(GEN_HEADERS ${GEN_DIR}/nanomrac.h ${GEN_DIR}/nanomracPubSubTypes.h)
add_custom_command(
  OUTPUT ${GEN_SOURCES} ${GEN_HEADERS}
  COMMAND ${CMAKE_COMMAND} -E make_directory ${GEN_DIR}
  COMMAND ${FASTDDSGEN} -replace -d ${GEN_DIR} ${NANOMRAC_IDL}
  DEPENDS ${NANOMRAC_IDL}
  COMMENT "fastddsgen nanomrac.idl"
  VERBATIM)
add_library(nanomrac_msgs STATIC ${GEN_SOURCES})
add_library(nanomrac::msgs ALIAS nanomrac_msgs)
target_include_directories(nanomrac_msgs SYSTEM PUBLIC ${CMAKE_BINARY_DIR}/generated)
target_link_libraries(nanomrac_msgs PUBLIC fastcdr fastrtps)
# Generated code: not ours to fix warnings in.
target_compile_options(nanomrac_msgs PRIVATE -w)
