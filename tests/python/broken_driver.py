#!/usr/bin/env python3
"""Test-only: the example truth-plant driver with one deliberate breach of the driver contract, so that
`turret driver-check` can be shown to fail exactly the clause it breaks.

    broken_driver.py skip-seq|no-safe-state|ignore-end|no-life-lock [truth_plant.py arguments...]

skip-seq       every 50th tick publishes seq k - 1 again instead of k, so seq repeats and then skips k
no-safe-state  the watchdog fires and flags SAFE_APPLIED, but the held voltages stay applied
ignore-end     END_OF_RUN is not obeyed: the driver runs on until --max-duration-s
no-life-lock   takes no life lock (optional: breaks no clause; driver-check reports it)
"""

import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "drivers", "python"))
import truth_plant  # noqa: E402

FAULTS = ("skip-seq", "no-safe-state", "ignore-end", "no-life-lock")

if __name__ == "__main__":
    if len(sys.argv) < 2 or sys.argv[1] not in FAULTS:
        print("usage: broken_driver.py %s [truth_plant.py args]" % "|".join(FAULTS), file=sys.stderr)
        sys.exit(2)
    sys.exit(truth_plant.main(sys.argv[2:], faults={sys.argv[1]}))
