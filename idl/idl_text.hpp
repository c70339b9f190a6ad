#pragma once
// The text of idl/nanomrac.idl, compiled in (the MCAP schema data of every recording).
#include <string_view>

namespace nanomrac::msg {
std::string_view idl_text() noexcept;
}  // namespace nanomrac::msg
