# nanomrac::sim — closed-loop experiments offline: the same law, estimator and twin
# objects as the services. Pure (no I/O).
add_library(nanomrac_sim STATIC experiment.cpp scan.cpp ident.cpp)
add_library(nanomrac::sim ALIAS nanomrac_sim)
target_link_libraries(nanomrac_sim PUBLIC nanomrac::config nanomrac::loop nanomrac::control nanomrac::estimation nanomrac::twin nanomrac::scan nanomrac::ident)
