"""python -m services.rollout --config FILE [--set k=v] [--instance ID]"""

import sys

from services.runner import module_main

sys.exit(module_main("rollout"))
