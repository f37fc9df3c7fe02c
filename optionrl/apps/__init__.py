"""Hydra entry points: ``optionrl-train`` (:mod:`optionrl.apps.train`) and ``optionrl-eval``."""
