"""`python -m sitl SCENARIO`: the real-time SITL process (see sitl.process)."""

import sys

from coop_fc.cli.sitl import main
from coop_fc.typed_config import ConfigError

try:
    sys.exit(main())
except ConfigError as e:
    sys.exit(f"sitl: configuration error: {e}")
