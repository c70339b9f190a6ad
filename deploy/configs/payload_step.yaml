# Fig. 10 through the services: no payload, 3 um 50 Hz triangle, payload added at 5 s.
# mrac-plant serves the twin in lockstep; the loop applies every theta_c at valid_from,
# so this run reproduces `mrac sim --experiment payload-step` sample for sample
# (with theta_delay 400: `mrac sim` uses 1 unless told; see docs/services.md).
experiment: {preset: payload-step, duration_s: 10}
estimator: {map_every: 40, theta_delay: 400}
twin: {mode: twin, seed: 1}
loop: {clock: lockstep, daq: dds}
