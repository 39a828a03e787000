"""``python -m ftcosim.campaign FILE ...`` is ``ftcosim campaign FILE ...``."""
import sys

from ftcosim.campaign.cli import main

sys.exit(main())
