"""Adaptation benchmark (issue 16): the same as `spikeosc adapt-bench` (see its --help).

    python benchmarks/adaptation.py --seeds 0,1,2 --reaches 20 --train-reaches 10 \
        --long-reaches 100 --workers 2 --out out/adaptation
"""

import sys

from spikeosc.cli import main

if __name__ == "__main__":
    sys.exit(main(["adapt-bench", *sys.argv[1:]]))
