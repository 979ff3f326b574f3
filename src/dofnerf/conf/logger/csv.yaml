# Training logs: CSV only (<run>/logs/csv-N/metrics.csv); no TensorBoard event files.
csv: true
tensorboard: false
wandb: false
preview_images: false
wandb_project: dofnerf
