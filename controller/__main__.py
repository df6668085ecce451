import sys

from controller.commands import main

sys.exit(main())
