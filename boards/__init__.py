"""Boards: the supported boards (:mod:`.catalog`), their receiver and beacon tops
(:mod:`.tops`), build trees and bitstreams (:mod:`.build`) and Yosys resource reports
(:mod:`.resources`)."""

from .build import NEXTPNR_OPTS, build_tree, write_soc_verilog, write_verilog
from .catalog import BOARDS, Board
from .resources import FAMILIES, synthesize
from .tops import BeaconTop, ReceiverTop


__all__ = ["BOARDS", "Board", "ReceiverTop", "BeaconTop", "build_tree", "write_verilog", "write_soc_verilog", "synthesize",
           "FAMILIES", "NEXTPNR_OPTS"]
