"""`flowsim stability`: maps of where each method fails, with the derived bounds over them (MODEL.md §4)."""

from .command import cmd_stability as cmd_stability
from .command import run_maps as run_maps
from .maps import MapSpec as MapSpec
from .maps import all_maps as all_maps
