"""The paper's algorithms as TorchRL loss modules, one module per algorithm."""
