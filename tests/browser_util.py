"""Moved to drivefail_app.browser (kept while tests move to it)."""
from drivefail_app.browser import *  # noqa: F401,F403
from drivefail_app.browser import CHROMIUM, CHROMIUM_ARGS, PAGES, READY, REPO  # noqa: F401
