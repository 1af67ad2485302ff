# Second plant: a valve-controlled hydraulic cylinder working against a stiff load (not an
# integrator): valve lag τ = 0.05 s, a lightly damped hydraulic mode ωn = 60 rad/s, ζ = 0.1,
# and a transport dead time Td = 0.03 s (3 samples) as a second-order Padé approximant:
#   G(s) = 1.5 ωn² / ((τ s + 1)(s² + 2ζωn s + ωn²)) · (1 − sTd/2 + (sTd)²/12)/(1 + sTd/2 + (sTd)²/12)
# ROS 2 parameter file: every rgpc_ros node and the `rgpc` command read the `/**` section.
# Polynomials in s descend (python-control order); polynomials in q⁻¹ ascend.
/**:
  ros__parameters:
    plant:
      num: [108000.0, -21600000.0, 1440000000.0]
      den: [1.0, 232.0, 23573.333333333332, 1266666.6666666667, 65600000.0, 960000000.0]
      te: 0.01
    model:
      extra_delay: 0
      discretization: zoh
    gpc:                         # longer horizon for the dead time and the resonance
      n1: 1
      n2: 15
      nu: 1
      lambda: 0.5
      t_filter: [1.0]
    hinf:
      w1:                        # W1(s) = (s/2 + 3)/(s + 0.03): |Sd| < 1 % at low frequency, crossover ≈ 3 rad/s
        num: [0.5, 3.0]
        den: [1.0, 0.03]
      w3:                        # W3(s) = (1 + s/10)/(3.16 (1 + s/300)), as the paper's
        num: [0.1, 1.0]
        den: [0.010533333333333334, 3.16]
      domain: sampled
      regularize: 0.0
      time_budget: 10.0
    youla:
      rho: 0.999
      gamma_margin: 0.01
      q_order: 12
    scenario:
      duration: 5.0
      reference: {amplitude: 1.0, time: 0.0}
      disturbance: {amplitude: 0.35, time: 1.5}
      noise: {variance: 0.001, start: 2.5, seed: 0}
