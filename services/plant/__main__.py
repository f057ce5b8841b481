"""`python -m dqpid.services.plant ...`: the plant service (see service.py)."""

import sys

from dqpid.services.plant.service import main

sys.exit(main())
