"""``python -m contact_residuals``: the command line (see :mod:`contact_residuals.cli`)."""

from contact_residuals.cli import main

if __name__ == "__main__":
    raise SystemExit(main())
