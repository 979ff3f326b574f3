# @package backbone
# Grid backbone for tests: tiny planes, a few samples, schedules that fire within a dozen steps.
resolutions: [17, 33]
base_resolution: 9
upsample_steps: [2, 4]
density_features: 4
appearance_features: 4
density_hidden: 8
hidden: 16
num_coarse_samples: 16
num_samples: 8
proposal_resolution: 17
proposal_features: 4
occupancy_resolution: 16
occupancy_update_every: 2
occupancy_warmup_steps: 4
