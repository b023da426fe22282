"""``python -m ground_height_corrector.bench``."""

import sys

from ground_height_corrector.bench.run import main

sys.exit(main())
