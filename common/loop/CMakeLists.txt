# nanomrac::loop — the closed-loop core (law + Wm + theta_c at valid_from + anti-windup +
# tracking metrics), one tick, the DAQ interface with the in-process twin, and RunCore (one
# sample of a run: DAQ, tick, guard) shared by sim/ and services/loop. Pure: Eigen, the twin and the
# lock-free queue only.
add_library(nanomrac_loop STATIC run_spec.cpp tracking.cpp closed_loop.cpp theta_gate.cpp guard.cpp daq.cpp run_core.cpp)
add_library(nanomrac::loop ALIAS nanomrac_loop)
target_link_libraries(nanomrac_loop PUBLIC nanomrac::control nanomrac::rt nanomrac::twin nanomrac::scan nanomrac::ident)
