import sys

from fcservice.cli import main

sys.exit(main())
