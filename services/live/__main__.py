"""`python -m dqpid.services.live`: serve a run to Foxglove (see service.py)."""

import sys

from dqpid.services.live.service import main

sys.exit(main())
