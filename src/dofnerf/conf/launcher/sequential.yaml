# @package _global_
# Runs one after another in this process (Hydra's basic launcher, the default).
