"""``python -m bstcodec`` runs the ``bstc`` command line."""

from .cli import main

raise SystemExit(main())
