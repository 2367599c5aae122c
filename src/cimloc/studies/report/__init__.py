"""``cimloc report``: one self-contained HTML page with every reproduced figure and the
table of the paper's numbers beside ours.

:func:`build_report` finds the inputs (sweep folders, localization runs), draws each
section (Fig. 3b-e, 4a-c, 7, 8, 9, 10, 11, 12 and the banked-array study), takes the
chip's numbers from the sweeps or the CIM runs among the inputs, and writes the page
atomically.  A section whose data is missing says so on the page.
"""

from cimloc.lazy import lazy_exports

__getattr__, __dir__, __all__ = lazy_exports(
    __name__,
    {
        "cimloc.studies.report.build": ("build_report", "build_sections", "Report"),
        "cimloc.studies.report.model": ("Section", "Figure", "Claim"),
    },
)
