import sys

from loc2d.cli import main

sys.exit(main())
