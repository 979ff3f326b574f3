# Training logs (the default): CSV (<run>/logs/csv-N/metrics.csv) and TensorBoard (<run>/logs/tb), with
# the curve's preview renders (render | target | disparity) as images. View: tensorboard --logdir runs
csv: true
tensorboard: true
wandb: false
preview_images: true    # TensorBoard / W&B: the preview strip at every curve point
wandb_project: dofnerf
