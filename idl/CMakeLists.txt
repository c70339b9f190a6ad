# DDS types: fastddsgen at build time into the build tree (-replace, or stale code stays).
set(NANOMRAC_IDL ${CMAKE_CURRENT_SOURCE_DIR}/nanomrac.idl)
set(GEN_DIR ${CMAKE_BINARY_DIR}/generated/idl)
set(GEN_SOURCES ${GEN_DIR}/nanomrac.cxx ${GEN_DIR}/nanomracPubSubTypes.cxx)
set(GEN_HEADERS ${GEN_DIR}/nanomrac.h ${GEN_DIR}/nanomracPubSubTypes.h)
add_custom_command(
  OUTPUT ${GEN_SOURCES} ${GEN_HEADERS}
  COMMAND ${CMAKE_COMMAND} -E make_directory ${GEN_DIR} ${GEN_DIR}/tmp
  # -t: its preprocessed copy in the build tree, not /tmp/nanomrac.idl.cc (left there, and
  # shared by every build on the machine).
  COMMAND ${FASTDDSGEN} -replace -t ${GEN_DIR}/tmp -d ${GEN_DIR} ${NANOMRAC_IDL}
  DEPENDS ${NANOMRAC_IDL}
  COMMENT "fastddsgen nanomrac.idl"
  VERBATIM)
# The structs and their members as preprocessor lists (idl_fields.py): what the JSON codec
# and the PubSubType table expand, so that no list of IDL members is written by hand.
set(IDL_FIELDS ${GEN_DIR}/nanomrac_fields.h)
add_custom_command(
  OUTPUT ${IDL_FIELDS}
  COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/idl_fields.py ${NANOMRAC_IDL} ${IDL_FIELDS}
  DEPENDS ${NANOMRAC_IDL} ${CMAKE_CURRENT_SOURCE_DIR}/idl_fields.py
  COMMENT "idl_fields.py nanomrac.idl"
  VERBATIM)
add_library(nanomrac_msgs STATIC ${GEN_SOURCES} ${IDL_FIELDS})
add_library(nanomrac::msgs ALIAS nanomrac_msgs)
target_include_directories(nanomrac_msgs SYSTEM PUBLIC ${CMAKE_BINARY_DIR}/generated)
target_link_libraries(nanomrac_msgs PUBLIC fastcdr fastrtps)
# Generated code: not ours to fix warnings in.
target_compile_options(nanomrac_msgs PRIVATE -w)

# The gRPC lab API (nanomrac/lab/v1/lab.proto, proto root idl/): C++ messages and stubs
# with protobuf_generate + grpc_cpp_plugin, Python ones with protoc + grpc_python_plugin
# (Debian's protobuf-compiler-grpc, matching python3-grpcio and python3-protobuf), both
# into the build tree. The health proto is the standard interface, for clients.
set(PROTO_ROOT ${CMAKE_CURRENT_SOURCE_DIR})
set(PROTO_GEN ${CMAKE_BINARY_DIR}/generated/proto)
file(MAKE_DIRECTORY ${PROTO_GEN})
set(LAB_PROTOS ${PROTO_ROOT}/nanomrac/lab/v1/lab.proto ${PROTO_ROOT}/grpc/health/v1/health.proto)
add_library(nanomrac_lab_proto STATIC ${LAB_PROTOS})
add_library(nanomrac::lab_proto ALIAS nanomrac_lab_proto)
protobuf_generate(TARGET nanomrac_lab_proto LANGUAGE cpp IMPORT_DIRS ${PROTO_ROOT} PROTOC_OUT_DIR ${PROTO_GEN})
protobuf_generate(TARGET nanomrac_lab_proto LANGUAGE grpc GENERATE_EXTENSIONS .grpc.pb.h .grpc.pb.cc
                  PLUGIN "protoc-gen-grpc=$<TARGET_FILE:gRPC::grpc_cpp_plugin>"
                  IMPORT_DIRS ${PROTO_ROOT} PROTOC_OUT_DIR ${PROTO_GEN})
target_include_directories(nanomrac_lab_proto SYSTEM PUBLIC ${PROTO_GEN})
target_link_libraries(nanomrac_lab_proto PUBLIC protobuf::libprotobuf gRPC::grpc++)
target_compile_options(nanomrac_lab_proto PRIVATE -w)

find_program(GRPC_PYTHON_PLUGIN grpc_python_plugin REQUIRED)
# Python: the lab API as nanomrac.lab.v1.*; the standard protos (health, reflection) are
# compiled from a copy under nanomrac_std/ so that their modules do not land in the
# `grpc` package of python3-grpcio (the wire names, grpc.health.v1.Health etc., are those
# of the proto package and stay the same).
set(PY_GEN ${CMAKE_BINARY_DIR}/python)
set(PY_SRC ${CMAKE_BINARY_DIR}/generated/pyproto)
set(PY_OUT ${PY_GEN}/nanomrac/lab/v1/lab_pb2.py ${PY_GEN}/nanomrac/lab/v1/lab_pb2_grpc.py)
set(PY_INPUTS ${PROTO_ROOT}/nanomrac/lab/v1/lab.proto)
set(PY_COPIES)
foreach(std health/v1/health reflection/v1alpha/reflection)
  set(copy ${PY_SRC}/nanomrac_std/${std}.proto)
  add_custom_command(OUTPUT ${copy}
    COMMAND ${CMAKE_COMMAND} -E copy ${PROTO_ROOT}/grpc/${std}.proto ${copy}
    DEPENDS ${PROTO_ROOT}/grpc/${std}.proto VERBATIM)
  list(APPEND PY_COPIES ${copy})
  list(APPEND PY_OUT ${PY_GEN}/nanomrac_std/${std}_pb2.py ${PY_GEN}/nanomrac_std/${std}_pb2_grpc.py)
endforeach()
add_custom_command(
  OUTPUT ${PY_OUT}
  COMMAND ${CMAKE_COMMAND} -E make_directory ${PY_GEN}
  COMMAND protobuf::protoc -I ${PROTO_ROOT} --python_out=${PY_GEN} --grpc_python_out=${PY_GEN}
          --plugin=protoc-gen-grpc_python=${GRPC_PYTHON_PLUGIN} ${PY_INPUTS}
  COMMAND protobuf::protoc -I ${PY_SRC} --python_out=${PY_GEN} --grpc_python_out=${PY_GEN}
          --plugin=protoc-gen-grpc_python=${GRPC_PYTHON_PLUGIN} ${PY_COPIES}
  DEPENDS ${PY_INPUTS} ${PY_COPIES}
  COMMENT "protoc: Python stubs of the lab API"
  VERBATIM)
add_custom_target(nanomrac_lab_python ALL DEPENDS ${PY_OUT})

# The IDL's own text (MCAP schemas of the recordings: encoding omgidl).
set(IDL_TEXT_CPP ${GEN_DIR}/idl_text.cpp)
add_custom_command(
  OUTPUT ${IDL_TEXT_CPP}
  COMMAND ${CMAKE_COMMAND} -DIN=${NANOMRAC_IDL} -DOUT=${IDL_TEXT_CPP} -P ${CMAKE_CURRENT_SOURCE_DIR}/embed_text.cmake
  DEPENDS ${NANOMRAC_IDL} ${CMAKE_CURRENT_SOURCE_DIR}/embed_text.cmake
  COMMENT "embedding nanomrac.idl"
  VERBATIM)
file(MAKE_DIRECTORY ${GEN_DIR})
configure_file(${CMAKE_CURRENT_SOURCE_DIR}/idl_text.hpp ${GEN_DIR}/idl_text.hpp COPYONLY)
add_library(nanomrac_idl_text STATIC ${IDL_TEXT_CPP})
add_library(nanomrac::idl_text ALIAS nanomrac_idl_text)
target_include_directories(nanomrac_idl_text PUBLIC ${CMAKE_BINARY_DIR}/generated)
