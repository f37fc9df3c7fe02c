# No domain randomisation: every snake uses the nominal SnakeConfig.
enabled: false
ranges: {}
