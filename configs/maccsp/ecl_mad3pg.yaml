# ecl_mad3pg on maccsp; see _env.yaml and ../algos/ecl_mad3pg.yaml
extends: [../algos/ecl_mad3pg.yaml, _env.yaml]
