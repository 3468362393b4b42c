# permad3 on maccsp; see _env.yaml and ../algos/permad3.yaml
extends: [../algos/permad3.yaml, _env.yaml]
