import sys

from ftcosim._entry import main

sys.exit(main())
