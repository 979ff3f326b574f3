# Training logs: CSV, TensorBoard and Weights & Biases (needs `pip install wandb` and a login, or
# WANDB_MODE=offline). Set logger.wandb_project to choose the project.
csv: true
tensorboard: true
wandb: true
preview_images: true
wandb_project: dofnerf
