description: "Short HIL test: 5 m across the hall around an unknown post"
map: ../../config/scenarios/maps/hall.yaml
start: [2.0, 8.0, 0.0]
goal: [7.0, 8.0]
time_limit: 40
unknown_obstacles:
  - {type: circle, center: [4.5, 8.0], radius: 0.3}
lidar: {frequency: 50, resolution: 0.5, noise_std: 0.01}
