# /fo_controller parameters (ROS 2 parameter file: node name, then ros__parameters).
#   ros2 run fo_controllers controller --ros-args --params-file ros_ws/config/fo_controller.yaml
#   fo-bringup --params ros_ws/config/fo_controller.yaml [--controller FOPTID]
# Per-joint arrays are [joint 1, joint 2, joint 3]. Each controller type uses its subset
# (fo_controllers.laws.param_names): PID Kp Ki Kd | FOPID + lam mu | PTID + Kt n | FOPTID all.
# Bounds: gains [0, 350]; lam, mu [0, 2]; n [1, 300] (tilt order -1/n); 0 < wb < wh < pi/dt.
# Values: the rounded GWO-PSO tuning results used by fo_tuner's tests (circle trajectory).
fo_controller:
  ros__parameters:
    controller_type: PID
    Kp: [350.0, 350.0, 350.0]
    Ki: [5.0, 190.0, 350.0]
    Kd: [350.0, 350.0, 22.0]
    Kt: [278.0, 350.0, 223.0]
    lam: [0.16, 1.04, 1.10]
    mu: [0.45, 0.125, 0.32]
    n: [193.0, 208.0, 177.0]
    oustaloup_N: 5
    oustaloup_wb: 0.01
    oustaloup_wh: 100.0
    dt: 0.001
    lockstep: true
    bumpless_tau: 0.05          # s: decay of the output offset carried at a switch (0: off)
    publish_tracking_error: true
