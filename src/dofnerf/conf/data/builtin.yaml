# A built-in benchmark scene (generated on first use into the cache; see `dofnerf-scene list=true`).
# Keys, types and defaults: dofnerf.config.schema.BuiltinDataConfig.
defaults:
  - /schema/data/builtin@_here_
  - _self_
