"""``python -m mavlift`` is the ``mavlift`` command."""

from mavlift.cli import main

raise SystemExit(main())
