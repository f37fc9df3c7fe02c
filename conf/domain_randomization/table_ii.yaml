# Domain randomisation of paper Table II: each physical episode of each snake draws every
# parameter uniformly from its range (envs/tasks/domain_randomization.py).
enabled: true
ranges:
  ground_friction: [0.1, 1.5]
  wheel_friction: [0.05, 0.10]
  module_mass: [0.035, 0.075] # "rigid body mass" (kg)
  tail_mass: [0.065, 0.085] # kg
  head_mass: [0.075, 0.125] # kg
  max_pressure: [5.0, 12.0] # psi
  gravity_angle: [-0.001, 0.001] # rad, tilt in a random direction
