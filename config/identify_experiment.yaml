# Identification experiment: load this AFTER the plant's own file, e.g.
#   rgpc_loop --ros-args --params-file config/paper.yaml --params-file config/identify_experiment.yaml
# Open loop (excitation_node commands a PRBS); for closed loop under a served law set
# target: reference (the controller adds the PRBS to the reference step).
/**:
  ros__parameters:
    scenario:
      duration: 40.0                       # 4001 samples: 2/3 estimation, 1/3 validation
      disturbance: {amplitude: 0.0, time: 0.0}    # no load step during the experiment
      noise: {variance: 0.001, start: 0.0, seed: 0}
      excitation:
        shape: prbs
        target: command
        amplitude: 0.5
        band: 60.0                         # rad/s: PRBS bits held 4 samples at Te = 10 ms
        start: 0.0
        length: 0.0                        # to the end of the run
        seed: 1
