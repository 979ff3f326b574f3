# Arguments of lightning.Trainer (max_steps, callbacks and loggers are set by the framework).
accelerator: auto
devices: 1
deterministic: false
log_every_n_steps: 25
enable_progress_bar: true
