# nanomrac::estimation — pre-filter, regressor filters, adaptive laws and the estimator
# (Sections III-C, IV-B). Pure: Eigen and nanomrac::control only.
add_library(nanomrac_estimation STATIC prefilter.cpp regressor.cpp adaptive_law.cpp estimator.cpp run_estimator.cpp replay.cpp)
add_library(nanomrac::estimation ALIAS nanomrac_estimation)
target_link_libraries(nanomrac_estimation PUBLIC nanomrac::control)
