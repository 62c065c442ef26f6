# The paper's simulation (Sec. 6): robot diameter 0.5 m, 0.5 m/s, 0.8 rad/s, T = 0.05 s.
# Everything on 127.0.0.1 and the python-can virtual bus. Relative paths are relative to this
# file's folder (`agv config path`); `agv config show sim.yaml` prints every key.
# `agv run --config $(agv config path sim.yaml)` expects `agv mock-lidar` on 127.0.0.1:2111; the
# drives on the in-process virtual bus are what the HIL harness (agv_runtime/devtools/sim/hil.py)
# provides; with `agv mock-drive` in another process use python-can-remote:
#   --set can.interface=remote --set can.channel=ws://127.0.0.1:54701/
robot:
  radius: 0.25
  v_max: 0.5
  omega_max: 0.8
control:
  period: 0.05
lidar:
  host: 127.0.0.1
  port: 2111
  dialect: cola-a
can:
  interface: virtual
  channel: agv-sim
telemetry:
  robot_id: sim1
  zenoh:
    listen: ["tcp/127.0.0.1:7447"]
map:
  file: scenarios/maps/hall.yaml
mission:
  initial_pose: [2.0, 8.0, 0.0]
recorder:
  # Outside the package (it may be installed read-only); `agv sim` writes to its --out-dir.
  dir: /tmp/agv-sim-logs
drives:
  profile: cia402
  left_node_id: 1
  right_node_id: 2
  # The simulated drives are mock drives answering from a thread or, with python-can-remote,
  # another process behind a websocket, on a PC that also runs the planner and the simulator:
  # reply timeouts for that, not for a real bus (robot.yaml keeps the defaults). A busy PC
  # stalls a process for up to a second: each side's silence limit is above that, so a stall
  # is not taken for a lost drive (1 s) or a lost master (2 s). The fault paths are tested on
  # rigs with short limits.
  sdo_timeout: 1.0
  startup_timeout: 5.0
  state_timeout: 2.0
  heartbeat_loss_factor: 10.0
  comm_loss_ms: 2000
