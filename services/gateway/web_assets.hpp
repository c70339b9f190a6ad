#pragma once
// The web panel's files (services/gateway/web/), embedded at build time
// (cmake/embed_files.cmake): the gateway serves them from memory, nothing from the internet.
#include <cstddef>

namespace nanomrac::gateway::web {

struct Asset {
  const char* path;  // "/index.html", "/login.html", "/assets/panel.js", ...
  const char* mime;
  const unsigned char* data;
  std::size_t size;
};
extern const Asset kAssets[];
extern const std::size_t kAssetCount;

}  // namespace nanomrac::gateway::web
