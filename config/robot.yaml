# The paper's real AGV: SICK LMS111, T = 0.08 s, wheels up to 1.0 m/s.
robot:
  radius: 0.35
  v_max: 1.0
  omega_max: 1.0
control:
  period: 0.08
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
  # Zenoh stays on 127.0.0.1 until a session config is chosen: see config/zenoh/ (robot-lan.json5,
  # mtls-acl.json5) and set telemetry.zenoh.config_file.
recorder:
  # systemd's StateDirectory=agv (config/systemd/agv-runtime.service)
  dir: /var/lib/agv/logs
