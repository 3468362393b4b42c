# maddpg on maccsp; see _env.yaml and ../algos/maddpg.yaml
extends: [../algos/maddpg.yaml, _env.yaml]
