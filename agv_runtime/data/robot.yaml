# The paper's real AGV: SICK LMS111, T = 0.08 s, wheels up to 1.0 m/s.
# A field engineer's starting point: `agv config show robot.yaml > /etc/agv/robot.yaml` writes
# every key (defaults filled in) to edit; relative paths are relative to the file's folder.
robot:
  radius: 0.35
  v_max: 1.0
  omega_max: 1.0
control:
  period: 0.08
  # 0.08 s = 4 scan periods at 50 Hz: each tick runs 2 ms after a scan arrives.
  phase_lock: true
  phase_lag: 0.002
lidar:
  host: 192.168.0.1
  port: 2111
  dialect: cola-a
  frequency: 50
  resolution: 0.5
can:
  interface: socketcan
  channel: can0
  bitrate: 500000
telemetry:
  robot_id: agv1
  # Zenoh stays on 127.0.0.1 until a session config is chosen: see `agv config path zenoh`
  # (robot-lan.json5, mtls-acl.json5) and set telemetry.zenoh.config_file.
map:
  # the floor map the robot navigates on (map_server YAML; relative to this file)
  file: /etc/agv/maps/floor.yaml
mission:
  initial_pose: [0.0, 0.0, 0.0]
recorder:
  # systemd's StateDirectory=agv (`agv config path systemd/agv-runtime.service`)
  dir: /var/lib/agv/logs
drives:
  profile: zlac8015d
  node_id: 1
  wheel_radius: 0.085
  track_width: 0.40
  gear_ratio: 1.0
  encoder_cpr: 4096  # measure counts per wheel revolution on the unit (can_drive.md §2.1)
  left_polarity: 1
  right_polarity: -1
  max_motor_rpm: 300
  heartbeat_ms: 100
  comm_loss_ms: 500
