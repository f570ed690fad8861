"""`python -m flowsim_app.viewer`: the same as `flowsim-viewer`."""

import sys

from .cli import main

if __name__ == "__main__":
    sys.exit(main())
