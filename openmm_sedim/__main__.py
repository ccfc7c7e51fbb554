import sys

from openmm_sedim.app.cli import main

sys.exit(main())
