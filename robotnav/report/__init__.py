"""Reports of a run: its trace (:mod:`robotnav.report.trace`) and plots of it."""
