# Task curriculum of paper Sec. V-A for the 4-link snake (0.63 m long, ~0.05-0.1 m/s).
# Ordering (checked when built): goal_radius shrinks, fan_angle_deg widens, distance_high grows,
# distance_high - distance_low narrows. Final radius 0.175 m. Goals are sampled ahead of the head;
# level 0 asks for ~0.05-0.45 m of travel, the last level for ~0.9-1.1 m in a half-plane fan.
# success_rate sigma_i = 0.8 over the last n = 100 tasks (paper example: 0.9; 0.8 leaves room for
# the domain-randomised snakes that cannot turn sharply on low ground friction).
window: 100
levels:
  - {goal_radius: 0.45, fan_angle_deg: 20, distance_low: 0.50, distance_high: 0.90, success_rate: 0.8}
  - {goal_radius: 0.40, fan_angle_deg: 45, distance_low: 0.60, distance_high: 0.96, success_rate: 0.8}
  - {goal_radius: 0.35, fan_angle_deg: 70, distance_low: 0.70, distance_high: 1.02, success_rate: 0.8}
  - {goal_radius: 0.30, fan_angle_deg: 90, distance_low: 0.80, distance_high: 1.08, success_rate: 0.8}
  - {goal_radius: 0.25, fan_angle_deg: 120, distance_low: 0.90, distance_high: 1.14, success_rate: 0.8}
  - {goal_radius: 0.21, fan_angle_deg: 150, distance_low: 1.00, distance_high: 1.20, success_rate: 0.8}
  - {goal_radius: 0.175, fan_angle_deg: 180, distance_low: 1.10, distance_high: 1.26, success_rate: 0.8}
