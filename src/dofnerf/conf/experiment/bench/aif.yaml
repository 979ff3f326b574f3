# @package _global_
# Built-in benchmark stand-in for Table 5: all-in-focus inputs (train_mix f11). The paper doubles the
# schedule for all-in-focus inputs; the bench keeps the profile's step counts so that the five
# built-in tables stay within their CPU budget.
defaults:
  - bench/dof
  - _self_

data:
  train_mix: f11
