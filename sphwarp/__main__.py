import sys

from sphwarp.cli import main

sys.exit(main())
