"""Where the lower level runs: lanes, lane groups, and the executors that place them.

A *lane group* owns one lower level (one inner learner, or stand-ins) serving ``lanes / G``
lanes. An *executor* holds the G groups and makes each outer step one call to all of them:
configure the requested configurations, run the inner phase, evaluate J; it returns an
``upper.InnerResult``. Configurations go down; realized configurations, J and a few scalars
come up; nothing else crosses.

    SerialExecutor   the groups in this process, one after another (the default)
    RayExecutor      one Ray actor per group, all groups of a step at once; a local Ray,
                     or a cluster (``ray.address``)

Groups are built from a picklable build function ``build_lanes(index)`` handed down by
the factory: this package never reads the run's config.
"""

from .config import RayConfig
from .group import GroupFailure, LaneGroup
from .lanes import GroupLanes, PerLane
from .ray import RayExecutor, connect_ray
from .sac_lanes import SACLanes
from .serial import SerialExecutor, combine_stats, group_file, read_group_states

__all__ = ["GroupFailure", "LaneGroup", "GroupLanes", "PerLane", "RayConfig", "RayExecutor",
           "SACLanes", "SerialExecutor", "combine_stats", "connect_ray", "group_file",
           "read_group_states"]
