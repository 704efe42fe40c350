"""Whether a run's config is what a ``dher train`` command would start, for the scripts that keep
committed runs and run only what is missing (scripts/figure2.sh): a run "done" under other settings
(another DH frame, another number of pairs) must not pass for this command's.

    python scripts/same_settings.py CONFIG.json -- dher-train-flags...

CONFIG.json: a run's config.json, or its committed copy.  Prints nothing and exits 0 when they
match (the fields a resume may change, the torch threads and the run folder aside); else prints how they differ (``dh_frame='shifted' (this command:
'literal')``) and exits 1.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

from dher.cli import build_parser
from dher.compare.pool import config_mismatch
from dher.online.config import TrainConfig, config_from_args
from dher.online.train import RESUMABLE, config_from_dict


#: What may differ: what a resume may change, and the torch threads (the machine's share of cores,
#: as the tables treat it: runs of one label may differ in it).
KEEP = (*RESUMABLE, "torch_threads")


def stored(path: Path) -> dict:
    """A run's config as today's fields; keys starting with ``_`` are notes (a reconstructed run's
    ``_note``), not settings."""
    data = json.loads(path.read_text())
    return dataclasses.asdict(config_from_dict({k: v for k, v in data.items() if not k.startswith("_")}, path))


def mismatch(config_json: Path, flags: list[str]) -> str | None:
    args = build_parser().parse_args(["train", *flags])
    return config_mismatch(dataclasses.asdict(config_from_args(args, TrainConfig)), stored(config_json), KEEP)


def main(argv: list[str]) -> int:
    if len(argv) < 2 or argv[1] != "--":
        print(__doc__.strip().splitlines()[3].strip(), file=sys.stderr)
        return 2
    shown = mismatch(Path(argv[0]), argv[2:])
    if shown:
        print(shown)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
