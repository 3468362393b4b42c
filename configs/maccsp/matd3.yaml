# matd3 on maccsp; see _env.yaml and ../algos/matd3.yaml
extends: [../algos/matd3.yaml, _env.yaml]
