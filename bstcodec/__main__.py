"""``python -m bstcodec`` runs the ``bstc`` command line."""

from .apps.cli import main

raise SystemExit(main())
