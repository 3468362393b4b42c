"""python -m services.evaluator --config FILE [--set k=v] [--instance ID]"""

import sys

from services.evaluator.service import run_from_args

sys.exit(run_from_args())
