# Short curriculum for tests and the quick run: big acceptance radii and near goals first, a
# small window (20 tasks) and sigma = 0.6 so levels can rise within minutes. Levels 0-2 are
# reached by an untrained policy (it creeps forward); levels 4-5 need directed travel and turning
# (goals 0.6-0.7 m away within +-50-60 deg, reached within 0.2-0.15 m).
window: 20
levels:
  - {goal_radius: 0.40, fan_angle_deg: 20, distance_low: 0.45, distance_high: 0.60, success_rate: 0.6}
  - {goal_radius: 0.35, fan_angle_deg: 40, distance_low: 0.48, distance_high: 0.62, success_rate: 0.6}
  - {goal_radius: 0.30, fan_angle_deg: 60, distance_low: 0.52, distance_high: 0.64, success_rate: 0.6}
  - {goal_radius: 0.25, fan_angle_deg: 80, distance_low: 0.56, distance_high: 0.66, success_rate: 0.6}
  - {goal_radius: 0.20, fan_angle_deg: 100, distance_low: 0.60, distance_high: 0.68, success_rate: 0.6}
  - {goal_radius: 0.15, fan_angle_deg: 120, distance_low: 0.64, distance_high: 0.70, success_rate: 0.6}
