# permad3 on simple_tag; see _env.yaml and ../algos/permad3.yaml
extends: [../algos/permad3.yaml, _env.yaml]
