# A fast cell: the paper's task with a 250 Hz camera (640x480) and a 4 ms robot interface cycle
# (KUKA RSI-like), on the same arm and cable.
# SI units throughout. Every key is documented, with its default, in docs/config.md.

loop:
  period_s: 0.004                 # sensor sampling interval T (camera at 250 Hz)

robot:
  # KUKA KR 6/2-class arm (1.6 m reach), standard Denavit-Hartenberg, spherical wrist.
  dh:
    a_m:       [0.260, 0.680, -0.035, 0.0, 0.0, 0.0]
    d_m:       [0.675, 0.0, 0.0, 0.670, 0.0, 0.115]
    alpha_rad: [-1.5707963267948966, 0.0, -1.5707963267948966, 1.5707963267948966, -1.5707963267948966, 0.0]
  limits:
    position_min_rad:    [-3.22, -3.05, -2.10, -6.10, -2.09, -6.10]
    position_max_rad:    [ 3.22,  0.60,  2.70,  6.10,  2.09,  6.10]
    velocity_rad_s:      [2.72, 2.72, 2.72, 5.85, 6.20, 11.30]
    acceleration_rad_s2: [12.0, 12.0, 12.0, 25.0, 25.0, 40.0]
  home_joints_rad: [-0.5, -1.0, 0.2, 0.0, -1.0, 0.0]   # seeds the start pose's IK branch
  # robot.interface: rsi (KUKA RSI, #IPO_FAST) against linetrack-robotsim on this machine; on a
  # cell: listen_address the cabinet PC's RSI address (the file's IP_NUMBER when empty) and
  # controller_address the robot controller's.
  rsi:
    config_file: rsi/linetrack_axis_corrections.xml
    listen_address: 127.0.0.1
    controller_address: 127.0.0.1
  tool:
    flange_to_tcp_m: [0.0, 0.0, 0.25]         # TCP on the optical axis, 0.25 m above the plane
  camera_mount:                                 # nominal hand-eye transform aT_c
    flange_to_camera_m: [0.0, 0.0, 0.10]
    flange_to_camera_rpy_rad: [0.0, 0.0, 0.0]

camera:
  width_px: 640
  height_px: 480
  focal_length_px: [1000.0, 1000.0]   # 0.4 mm per pixel at 0.4 m
  principal_point_px: [319.5, 239.5]
  distortion: [-0.12, 0.05, 0.0005, -0.0003]   # k1 k2 p1 p2: a 12 mm C-mount lens (2.5 % barrel in the corners)
  exposure_s: 0.001
  line_time_s: 0                      # a global shutter (a rolling one: s per row, docs/cameras.md)
  latency_steps: 3                    # exposure, readout and transfer: the frame of step k arrives at k+3

cell:
  work_frame:                 # x along the programmed path, z up, origin on the work plane
    origin_m: [1.0, -0.65, 0.0]
    yaw_rad: 1.5707963267948966
  reference:                  # the programmed straight path (the cable is a priori unknown)
    tcp_height_m: 0.25
    start_m: 0.0
    end_m: 1.35
    speed_mps: 0.7            # the programmed speed (the controller's)
    accel_mps2: 3.0

vision:
  lookahead_steps: auto              # as many steps as fit the image at the speed (30 at 0.7 m/s)
  search_halfwidth_px: 30
  min_contrast: 40
  min_width_px: 2.0
  max_width_px: 25.0
  edge_margin_px: 3.0

control:
  feedforward: true
  feedforward_file: feedforward/sim-fast-mujoco.yaml   # the MuJoCo arm's, coupled, written by
                                                     # scripts/refine-feedforward.py (identify, then
                                                     # identify --from-recording on a commissioning
                                                     # line; sim-fast.yaml: the linear arm's)
  smoothing_degree: 3               # a cubic through each frame's points (docs/cameras.md, "The surface")
  smoothing_halfwidth_m: 0.008      # with time scaling: a local quadratic within +-8 mm about each grid point, the cubic where too few points (docs/speed.md)
  fusion: mean                    # repeated measurements of a step: newest | mean
  limit_margin: 0.02

identify:
  duration_s: 30.0
  amplitude_rad: 0.02
  min_frequency_hz: 0.2
  max_frequency_hz: 8.0
  future_taps: 8                   # 32 ms: the multisine's fit is as good as with 16, and the
                                   # plan's committed steps leave more of the view (docs/speed.md)
  past_taps: 2
  cross_taps: 8                    # the coupled model: each joint also from the others (docs/feedforward.md)
  ridge: 1.0e-6
  seed: 7

sim:
  seed: 1
  robot:
    model: mujoco                  # mujoco: the rigid-body arm under the vendor servo (docs/arm.md) |
                                   # linear: six second-order lags (the unit tests' arm), then with
                                   # control.feedforward_file: feedforward/sim-fast.yaml
    mujoco:
      model_file: arm/kr6_class.xml
    dead_time_steps: 2
    bandwidth_hz: [4.0, 4.0, 4.0, 6.0, 6.0, 6.0]
    damping: [0.8, 0.8, 0.8, 0.8, 0.8, 0.8]
    substeps: 8
    encoder_counts_per_rev: 1048576
    encoder_noise_rad: 1.0e-6
  camera:
    noise_sigma: 2.0
    distortion_error: [0.004, -0.003, 0.0001, 0.0001]   # the lens calibration's residual
    background_grey: 200
    line_grey: 40
    blur_sigma_px: 0.8
    vignetting: 0.3                   # 30 % less light in the farthest corner (lens and lamp)
    illumination_gradient: 0.15       # a lamp to one side: 15 % brighter across the image
    background_texture: 0.05          # the work plane's pattern: +- 5 % reflectance
    motion_blur_samples: 1
  line:
    width_m: 0.003
    # A real cable on a real plane (docs/cameras.md, "The surface"): a braid, a width that varies,
    # glints on its top, a 4 cm cover, two cables lying across it.
    texture: 0.1
    width_variation: 0.1
    glints_per_m: 20
    gaps_m: [1.05, 1.09]
    crossings: [0.5, 60, 0.9, -35]      # x_m, angle_deg pairs
    # Shaped like the paper's figure 1: lateral deviations of several cm, bends down to ~140 mm.
    points: [[-0.2, 0.0], [-0.15, 0.0], [-0.1, 0.0], [-0.05, 0.0], [0.0, 0.0], [0.05, 0.0],
             [0.1, 0.0], [0.15, 0.0], [0.2, 0.00287], [0.25, 0.0155], [0.3, 0.02913],
             [0.35, 0.03094], [0.4, 0.02192], [0.45, 0.01443], [0.5, 0.01253], [0.55, 0.01028],
             [0.6, 0.00069], [0.65, -0.018], [0.7, -0.03973], [0.75, -0.05386], [0.8, -0.05199],
             [0.85, -0.03376], [0.9, -0.00731], [0.95, 0.01576], [1.0, 0.02756], [1.05, 0.02828],
             [1.1, 0.0247], [1.15, 0.02424], [1.2, 0.02896], [1.25, 0.03376], [1.3, 0.03034],
             [1.35, 0.01386], [1.4, -0.01253], [1.45, -0.03857], [1.5, -0.05296], [1.55, -0.05028],
             [1.6, -0.03418], [1.65, -0.01443], [1.7, -0.00027], [1.75, 0.00547]]
  truth:                      # what the nominal calibration gets wrong (paper sec. 2)
    time_offset_s: 0.0
    optical_axis_rotation_rad: 0.0
    scale_error: 0.0

evaluation:
  skip_s: 0.1
