# Easy, short curriculum for tests and the quick run: goals close ahead, big acceptance radii,
# a small window (20 tasks) and sigma = 0.6 so the level can rise within minutes.
window: 20
levels:
  - {goal_radius: 0.40, fan_angle_deg: 20, distance_low: 0.45, distance_high: 0.60, success_rate: 0.6}
  - {goal_radius: 0.35, fan_angle_deg: 40, distance_low: 0.48, distance_high: 0.62, success_rate: 0.6}
  - {goal_radius: 0.30, fan_angle_deg: 60, distance_low: 0.52, distance_high: 0.64, success_rate: 0.6}
  - {goal_radius: 0.25, fan_angle_deg: 80, distance_low: 0.56, distance_high: 0.66, success_rate: 0.6}
