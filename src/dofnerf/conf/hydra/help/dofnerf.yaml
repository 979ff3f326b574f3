# --help of the dofnerf apps: the config groups, then every key with its current value and what it
# does (the documentation under each field of the schemas, dofnerf.config.help).
app_name: dofnerf-${hydra.job.name}
header: |
  ${hydra.help.app_name}: override any key with key=value, choose a group option with group=option
  (both as many times as needed); `${hydra.help.app_name} <overrides> --help` lists that composition.
footer: |
  Powered by Hydra (https://hydra.cc); --hydra-help lists Hydra's own options.
template: |
  ${hydra.help.header}
  == Config groups (group=option) ==
  $APP_CONFIG_GROUPS

  == Keys (key=current value, then what it does) ==
  ${dofnerf.config_help:}

  ${hydra.help.footer}
