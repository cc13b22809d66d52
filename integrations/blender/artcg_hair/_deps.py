"""artcg's numpy-only modules: the installed/checked-out ``artcg`` package, else the copy bundled by build.py."""

try:  # development: the artcg checkout (or package) on sys.path; imports no torch
    from artcg import activity, cards, config, experiment, files, generate, generator, runtime  # noqa: F401
except ImportError:
    from ._artcg import activity, cards, config, experiment, files, generate, generator, runtime  # noqa: F401
