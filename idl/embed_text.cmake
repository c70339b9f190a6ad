# Writes OUT: a C++ source whose msg::idl_text() returns the text of IN (nanomrac.idl), so
# that recordings embed the exact IDL their payloads were written with (MCAP schema data).
file(READ ${IN} content)
file(WRITE ${OUT} "// Generated from nanomrac.idl by idl/embed_text.cmake: do not edit.\n#include \"idl/idl_text.hpp\"\nnamespace nanomrac::msg {\nstd::string_view idl_text() noexcept {\n  static constexpr char text[] = R\"NANOMRAC_IDL(${content})NANOMRAC_IDL\";\n  return {text, sizeof text - 1};\n}\n}  // namespace nanomrac::msg\n")
