# signals are handled from the first line of `python -m bench` (bench/signals.py)
from bench.signals import PROCESS

PROCESS.install(deferred=True)

from bench.cli import main  # noqa: E402

raise SystemExit(main())
