# /fo_controller parameters (ROS 2 parameter file: node name, then ros__parameters).
#   ros2 run fo_controllers controller --ros-args --params-file fo_controller.yaml
#   fo-bringup --params fo_controller.yaml [--controller FOPTID]
# One gain set per controller type (parameters PID.Kp, FOPTID.lam, ...): switching
# controller_type switches to that type's set. Per-joint arrays: [joint 1, 2, 3].
# Bounds: gains [0, 350]; lam, mu [0, 2]; n [1, 300] (tilt order -1/n); 0 < wb < wh < pi/dt.
# Written by fo_controllers.params_file.write_params_file (fo-tune writes <out>/fo_controller.yaml).
# Gains: best of fo-tune PID J = 1.09141, FOPID J = 0.800715, PTID J = 0.746922, FOPTID J = 0.558894
fo_controller:
  ros__parameters:
    controller_type: PID
    PID:
      Kp: [348.74713821236065, 350.0, 349.9448883595906]
      Ki: [5.303930591424309, 190.81291817795923, 350.0]
      Kd: [350.0, 350.0, 22.343483271559855]
    FOPID:
      Kp: [348.1683690536838, 350.0, 350.0]
      Ki: [58.99729483331679, 350.0, 350.0]
      Kd: [347.21543607976736, 350.0, 47.415240518944394]
      lam: [0.06486770765932165, 0.8987152979044711, 1.0256598941891266]
      mu: [0.6191201497306476, 0.1276709640969252, 0.20126394417256396]
    PTID:
      Kp: [350.0, 350.0, 350.0]
      Ki: [18.348494714964612, 342.468067909319, 350.0]
      Kd: [350.0, 350.0, 64.11389616981484]
      Kt: [350.0, 349.9960794120385, 350.0]
      n: [114.38102272324603, 94.02169088012565, 114.5954607736752]
    FOPTID:
      Kp: [343.5392796463005, 350.0, 350.0]
      Ki: [332.6501421648777, 350.0, 344.9352980949781]
      Kd: [350.0, 347.71756548081413, 274.70381257015026]
      Kt: [253.8925914275838, 350.0, 120.58370013920133]
      lam: [0.09825602454927879, 1.0678251476041167, 1.0695576347912683]
      mu: [0.4385156697172272, 0.14176530207328603, 0.2986632513405148]
      n: [46.449592812372934, 194.3770373606587, 164.9132764257705]
    oustaloup_N: 5
    oustaloup_wb: 0.01
    oustaloup_wh: 100.0
    dt: 0.001
    bumpless_tau: 0.05   # s: decay of the output offset at a switch (0: off)
    publish_tracking_error: true
