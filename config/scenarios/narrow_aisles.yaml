description: "Harder: drive a 1.2 m shelf aisle east, round the end and back west down another 1.2 m aisle"
map: maps/aisles.yaml
start: [6.0, 3.6, 0.0]
goal: [24.0, 11.4]
time_limit: 180
lidar: {frequency: 50, resolution: 0.5, noise_std: 0.01}
