"""netdsl: reaction networks written as text, compiled to kernels, coupled to kinematic growth."""

__version__ = "0.1.0"
