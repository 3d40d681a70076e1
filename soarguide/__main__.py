import sys

from soarguide.cli import main

sys.exit(main())
