# proto/: Cap'n Proto schemas, one file per concern, compiled into one library.
file(GLOB polyak_schemas CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.capnp)
set(CAPNPC_SRC_PREFIX ${CMAKE_CURRENT_SOURCE_DIR})
set(CAPNPC_OUTPUT_DIR ${CMAKE_CURRENT_BINARY_DIR}/polyak/proto)
file(MAKE_DIRECTORY ${CAPNPC_OUTPUT_DIR})
capnp_generate_cpp(polyak_proto_sources polyak_proto_headers ${polyak_schemas})
add_library(polyak_proto STATIC ${polyak_proto_sources})
target_include_directories(polyak_proto PUBLIC ${CMAKE_CURRENT_BINARY_DIR})
target_link_libraries(polyak_proto PUBLIC CapnProto::capnp)
