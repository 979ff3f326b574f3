# Arguments of lightning.Trainer (max_steps, callbacks and loggers are set by the framework).
# Keys, types and defaults: dofnerf.config.schema.TrainerConfig (this option changes none of them).
