"""navjax behind Gymnasium's API (the ``gym`` extra): ``import navjax.gym`` registers
the ids ``navjax/train-v0``, ``navjax/density-1-v0`` ... ``navjax/dynamic-5-v0`` and
``navjax/nav-v0``. The environments are `navjax.interop.gym`'s."""

from navjax.interop.gym import NavJaxEnv, NavJaxVectorEnv

__all__ = ["NavJaxEnv", "NavJaxVectorEnv"]
