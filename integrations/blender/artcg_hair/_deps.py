"""artcg's numpy-only modules: the installed/checked-out ``artcg`` package, else the copy bundled by build.py."""

try:  # development: the artcg checkout (or package) on sys.path; imports no torch
    from artcg import config, files  # noqa: F401
    from artcg.geometry import cards, children, groom  # noqa: F401
    from artcg.hosts import activity, experiment  # noqa: F401
    from artcg.runtime import decoder as runtime, generator, source as generate  # noqa: F401
except ImportError:
    from ._artcg import config, files  # noqa: F401
    from ._artcg.geometry import cards, children, groom  # noqa: F401
    from ._artcg.hosts import activity, experiment  # noqa: F401
    from ._artcg.runtime import decoder as runtime, generator, source as generate  # noqa: F401
