description: "Harder: five dynamic obstacles crossing and walking along the hall"
map: maps/hall.yaml
start: [2.0, 8.0, 0.0]
goal: [22.0, 8.0]
time_limit: 150
dynamic_obstacles:
  - {type: circle, radius: 0.3, waypoints: [[6.0, 2.0], [6.0, 10.4]], speed: 0.5, loop: true}
  - {type: circle, radius: 0.3, waypoints: [[10.0, 14.0], [10.0, 2.0]], speed: 0.4, loop: true, start_time: 1.0}
  - {type: circle, radius: 0.25, waypoints: [[14.0, 2.0], [14.0, 14.0]], speed: 0.6, loop: true, start_time: 3.0}
  - {type: circle, radius: 0.35, waypoints: [[21.0, 9.5], [4.0, 9.5]], speed: 0.3, loop: false, start_time: 0.0}
  - {type: circle, radius: 0.3, waypoints: [[18.0, 5.0], [20.0, 11.0], [16.0, 11.0]], speed: 0.4, loop: true, start_time: 5.0}
lidar: {frequency: 50, resolution: 0.5, noise_std: 0.01}
