"""python -m services.router --config FILE [--set k=v] [--instance ID]"""

import sys

from services.runner import module_main

sys.exit(module_main("router"))
