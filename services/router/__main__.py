"""`python -m dqpid.services.router ...`: a Zenoh router (see service.py)."""

import sys

from dqpid.services.router.service import main

sys.exit(main())
