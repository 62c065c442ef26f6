description: "Built-in demo (agv sim with no arguments): across the warehouse along a shelf aisle, past a pallet left in the aisle that is not on the map, with a person walking up and down the cross aisle"
map: ../maps/warehouse.yaml
start: [2.0, 7.8, 0.0]
goal: [56.0, 24.0]
time_limit: 240
unknown_obstacles:
  - {type: box, center: [20.0, 15.4], size: [1.2, 0.8], yaw: 0.1}
dynamic_obstacles:
  - {type: circle, radius: 0.3, waypoints: [[27.3, 11.5], [27.3, 19.5]], speed: 0.5, loop: true, start_time: 0.0}
lidar: {frequency: 50, resolution: 0.5, noise_std: 0.01}
# The robot navigates with its map-based localizer, as on a real floor: wheel odometry alone
# drifts (in HIL the mock drive's encoders and the simulated wheels are sampled apart).
set:
  localization.method: scan_match
