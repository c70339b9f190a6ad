# nanomrac::design — a design query and its analysis as one document (mrac design, the
# gateway's design and validate calls).
add_library(nanomrac_design STATIC design_report.cpp)
add_library(nanomrac::design ALIAS nanomrac_design)
target_link_libraries(nanomrac_design PUBLIC nanomrac::control nlohmann_json::nlohmann_json)
