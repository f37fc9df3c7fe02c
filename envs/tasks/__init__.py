"""Goal-tracking tasks: curriculum, goal tracking, the snake goal task and its env faces.

Importing this package registers the Gymnasium id ``optionrl/SoftSnakeGoal-v0``
(:class:`optionrl_envs.tasks.snake_gym.SoftSnakeGoalEnv`, 1000-step time limit).
"""

from gymnasium.envs.registration import register, registry

GYM_ID = "optionrl/SoftSnakeGoal-v0"

if GYM_ID not in registry:
    register(
        id=GYM_ID,
        entry_point="optionrl_envs.tasks.snake_gym:SoftSnakeGoalEnv",
        max_episode_steps=1000,
    )
