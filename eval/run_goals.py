"""Evaluate a policy on a task's predefined goals (``eval/evaluator.py``): the evaluator's documented entry
point, the same command as ``mango eval``. Options: ``python eval/run_goals.py --help``.

    python eval/run_goals.py --run runs/demo --episodes 50 --out runs/demo/goals.json
    python eval/run_goals.py --policy expert --task lift-barrier --episodes 10
"""

import sys

if __name__ == "__main__":
    from mangobench.commands.evaluate import main

    sys.exit(main())
