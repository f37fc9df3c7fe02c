# The default soft snake (SnakeConfig overrides; envs/snake/README.md "K_f as the speed lever"):
# flow-limited chambers filling and venting at 3.5 psi/s (a soft chamber fed through a valve
# fills at a limited rate), on which K_f is the velocity lever as in the paper's Sec. IV-C.
fill_rate: 3.5
