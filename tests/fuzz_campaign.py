"""The fuzz campaign of ``make fuzz``: random mutations of valid BVH, ASF, AMC and model files
for ``FUZZ_SECONDS`` seconds per reader (default 60), each case limited to 10 s (SIGALRM);
prints per reader the cases, valid results, clean errors, crashes (any other exception) and
hangs. Exit status 1 when there is a crash or a hang.

    python tests/fuzz_campaign.py [--seconds S] [--seed N]
"""

from __future__ import annotations

import argparse
import os
import random
import signal
import sys
import time
import traceback
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from fuzz_mutations import CHECKS, OPERATORS, mutate, seeds  # noqa: E402


class _Hang(BaseException):
    pass


def _alarm(signum: int, frame: object) -> None:
    raise _Hang


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=float(os.environ.get("FUZZ_SECONDS", 60)))
    ap.add_argument("--seed", type=int, default=int(os.environ.get("FUZZ_SEED", 0)))
    args = ap.parse_args()
    signal.signal(signal.SIGALRM, _alarm)
    corpus = seeds()
    bad = 0
    for name, check in CHECKS.items():
        rnd = random.Random(f"{args.seed}-{name}")
        counts = dict.fromkeys(("cases", "valid", "clean", "crashes", "hangs"), 0)
        start = time.monotonic()
        while time.monotonic() - start < args.seconds:
            base = rnd.choice(corpus[name])
            ops = [
                (rnd.randrange(len(OPERATORS)), rnd.randrange(2**32))
                for _ in range(rnd.randint(1, 4))
            ]
            data = mutate(base, ops)
            counts["cases"] += 1
            signal.alarm(10)
            try:
                counts[check(data)] += 1
            except _Hang:
                counts["hangs"] += 1
                print(f"{name}: hang with ops {ops}", file=sys.stderr)
            except Exception:
                counts["crashes"] += 1
                if counts["crashes"] <= 3:
                    print(f"{name}: crash with ops {ops}", file=sys.stderr)
                    traceback.print_exc()
            finally:
                signal.alarm(0)
        bad += counts["crashes"] + counts["hangs"]
        print(
            f"FUZZ {name}: cases {counts['cases']}, valid {counts['valid']}, clean errors "
            f"{counts['clean']}, crashes {counts['crashes']}, hangs {counts['hangs']}",
            flush=True,
        )
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
