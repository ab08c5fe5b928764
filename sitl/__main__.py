"""`python -m sitl SCENARIO`: the real-time SITL process (see sitl.process)."""

import sys

from coop_fc.cli import run_verb
from coop_fc.cli.sitl import parser, run

sys.exit(run_verb(run, parser().parse_args(), prog="sitl"))
