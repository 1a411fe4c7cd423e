# seca_ros parameters, ROS 2 parameter-file format: every node reads this file
# with `--ros-args --params-file config/seca_params.yaml`, and the pure-Python
# core (seca simulate / analyze) loads the `/**` section into frozen dataclasses
# (seca_ros/params.py), validated once. SI units throughout (REP-103).
# Reference rig of shared SECA_MODEL.md §2; the scenario of §3.
/**:
  ros__parameters:
    plant:
      Rm: 0.35          # armature resistance [ohm]
      Lm: 2.0e-4        # armature inductance [H]
      kt: 0.05          # torque constant [N m/A]
      km: 0.05          # back-EMF constant [V s/rad]
      Jm: 5.0e-5        # motor inertia [kg m^2]
      fcm: 0.02         # motor Coulomb friction [N m]
      fsm: 0.03         # motor static friction [N m]
      omega_ms: 2.0     # motor Stribeck speed [rad/s]
      sigma0m: 100.0    # motor bristle stiffness [N m/rad]
      sigma1m: 0.05     # motor bristle damping [N m s/rad]
      sigma2m: 1.0e-4   # motor viscous friction [N m s/rad]
      Ng: 300.0         # gear ratio motor -> plate [-]
      ka: 15000.0       # link stiffness, plate side [N m/rad]
      Ja: 0.012         # plate inertia [kg m^2]
      fca: 3.0          # plate Coulomb friction [N m]
      fsa: 3.5          # plate static friction [N m]
      omega_as: 0.02    # plate Stribeck speed [rad/s]
      sigma0a: 150000.0 # plate bristle stiffness [N m/rad]
      sigma1a: 42.0     # plate bristle damping [N m s/rad]
      sigma2a: 25.0     # plate viscous friction [N m s/rad]
      rp: 0.08          # pinion radius [m]
      alpha_wedge: 0.314159  # wedge angle [rad] (18 deg)
      mu: 0.30          # clutch friction coefficient of the plant [-]
      mu_min: 0.20      # configured mu range: self-locking (beta - mu Rc <= 0)
      mu_max: 0.40      #   is rejected anywhere in [mu_min, mu_max]
      Rc: 0.10          # effective clutch radius [m]
      kp: 5000000.0  # clutch pack stiffness [N/m]
      x_kiss: 1.5e-3    # free travel before the disks touch [m]
      u_max: 12.0       # supply voltage limit [V]
    sensor:
      sample_period: 1.0e-3    # Ts [s]
      encoder_counts: 4096     # counts per motor revolution
      voltage_noise_rms: 0.0   # noise on the measured voltage [V rms]
      noise_seed: 1
    controller:
      pole_real: 30.0          # (s + 30)(s^2 + 2 zeta wn s + wn^2)
      zeta: 0.8
      omega_n: 100.0           # [rad/s]
      ff_tanh_speed: 0.5       # tanh smoothing of sgn in the feed-forward [rad/s]
    observer:
      mu0: 0.30                # nominal mu of the clutch-torque map (12)
      gamma0: 100.0            # PI observer gain [1/s]
      rise_ks: 100.0           # RISE K0 + 1 [1/s]
      rise_alpha: 1.0          # RISE alpha [1/s]
      rise_k1: 29000.0          # RISE K1 [rad/s^3]
      gap_reset: 0.05           # a stamp gap longer than this resets both observers [s]
      friction_model: static    # static: the paper's phi1 sgn(w) + phi2 w; lugre: with memory
    scenario:
      t_contact: 0.70          # tc [s]
      t_engaged: 1.70          # te [s]
      duration: 2.5            # [s]
      clutch_torque_target: 200.0  # Tc at full engagement, sets theta_f [N m]
    simulation:
      internal_rate_hz: 10000.0    # plant integrator rate [Hz]
