"""Reports of a finished run: the trace of what happened (:mod:`.trace`) and its plot and
animation (:mod:`.plot`). Application layer: the algorithms, the simulator and the drivers never
import it. matplotlib is imported lazily, inside the plotting functions only."""
