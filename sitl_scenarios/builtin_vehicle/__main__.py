"""``python -m sitl_scenarios.builtin_vehicle``: one built-in vehicle process."""

import sys

from sitl_scenarios.cmd_vehicle import main

sys.exit(main())
