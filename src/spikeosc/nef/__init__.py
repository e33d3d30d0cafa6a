"""NEF pools of emulated silicon neurons: neuron models, encoders, tuning, decoders, compile().

`compile_controller` and `build_neurobot` are imported lazily so that the runtime, which only
needs the neuron kernels and the compiled file, never imports sympy.
"""

from spikeosc.nef.compiled import CompiledController, CompiledFileError, CompiledPool
from spikeosc.nef.neurons import (LIF, MODELS, NeurogridQIF, lif_step, model_from_config, qif_block,
                                  qif_constants, qif_step)

__all__ = ["LIF", "MODELS", "NeurogridQIF", "CompiledController", "CompiledFileError",
           "CompiledPool", "build_neurobot", "compile_controller", "lif_step", "qif_step",
           "model_from_config", "qif_block", "qif_constants"]


def __getattr__(name):
    if name in ("compile_controller", "build_neurobot", "compile_pool"):
        from spikeosc.nef import compile as _compile

        return getattr(_compile, name)
    raise AttributeError(f"module 'spikeosc.nef' has no attribute {name!r}")
