# permad3 on simple_adversary; see _env.yaml and ../algos/permad3.yaml
extends: [../algos/permad3.yaml, _env.yaml]
