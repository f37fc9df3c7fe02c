# One stage: every part learns, no behaviour override.
stages:
  - name: train
