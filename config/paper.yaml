# Reproduces the seed paper (robustified GPC, hydraulic actuator), §5.
# ROS 2 parameter file: every rgpc_ros node and the `rgpc` command read the `/**` section.
# Polynomials in s descend (python-control order); polynomials in q⁻¹ ascend.
/**:
  ros__parameters:
    plant:                       # true plant G(s) = 9000 / (s³ + 30 s² + 700 s + 1000), Eq. (23)
      num: [9000.0]
      den: [1.0, 30.0, 700.0, 1000.0]
      te: 0.01                   # sample time Te [s]; the loop is simulated under exact ZOH
    model:                       # the model the GPC is designed on
      extra_delay: 1             # the paper's printed R0/S0/T0 come from a two-delay model
      discretization: zoh        # the paper says Tustin, but its numbers are ZOH
    gpc:                         # (N2, Nu, λ) = (6, 1, 0.04), N1 = 1
      n1: 1
      n2: 6
      nu: 1
      lambda: 0.04
      t_filter: [1.0]            # C/T filter, ascending q⁻¹
    hinf:
      w1:                        # W1(s) = (1 + (s/30)²) / (0.01 (1 + s)²), Eq. (25)
        num: [0.0011111111111111111, 0.0, 1.0]
        den: [0.01, 0.02, 0.01]
      w3:                        # W3(s) = (1 + s/10) / (3.16 (1 + s/300)), Eq. (26)
        num: [0.1, 1.0]
        den: [0.010533333333333334, 3.16]
      # no W2: the paper prints none. The sampled problem is regular without it.
      domain: sampled            # design for the loop that runs (w-plane, ZOH plant)
      regularize: 0.0            # the continuous problem without W2 is singular: reported, not served
      time_budget: 10.0
    youla:
      integral_time: 1.0         # [s] integral action of robustified_integral: ρ = exp(−Te/τ) = 0.99005
                                 # (≤ 0.01 % load error 1 s after the step; |W1·Sd|, |W3·Sc| < 1)
      gamma_margin: 0.01
      q_order: 12
    scenario:                    # Figs 5–6, Table 1
      duration: 5.0
      reference: {amplitude: 1.0, time: 0.0}
      disturbance: {amplitude: 0.35, time: 1.5}   # load step on the plant output
      noise: {variance: 0.001, start: 2.5, seed: 0}  # η ~ N(0, 0.001) on the measurement
