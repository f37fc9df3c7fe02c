"""Hydra configs of optionrl (loaded by the apps as ``pkg://optionrl.conf``)."""
