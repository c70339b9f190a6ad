# The services (loop, estimator, plant, gateway, recorder) land here, one folder each.
