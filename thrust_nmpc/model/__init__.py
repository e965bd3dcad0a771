"""The vehicle model: parameters and input set (4), dynamics (1)-(3), the feedback-linearisation
controller (22)-(26), the costs (8)-(9), and the inner loop's responses (first- or second-order
attitude, motor lag, dead times) driving the translational dynamics (:mod:`.inner_loop`).  numpy only."""

from .costs import quadratic_form, stage_cost, terminal_cost
from .inner_loop import Discretisation, InnerLoop, Layout, LinearStructure, linear_structure, step_array
from .dynamics import acceleration, acceleration_array, h, input_matrix, simulate, state_matrix, step
from .local_controller import FeedbackGains, closed_loop_matrix, feedback_law, u_loc, virtual_inputs
from .vehicle import Vehicle

__all__ = [
    "Vehicle",
    "state_matrix", "input_matrix", "acceleration", "acceleration_array", "h", "step", "simulate",
    "FeedbackGains", "closed_loop_matrix", "virtual_inputs", "feedback_law", "u_loc",
    "quadratic_form", "stage_cost", "terminal_cost",
    "InnerLoop", "Layout", "Discretisation", "LinearStructure", "linear_structure", "step_array",
]
