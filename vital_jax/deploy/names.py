"""Names the deploy command lines offer as choices, importable without JAX."""

# What runs an exported policy's network (`vital_jax.deploy.policy.Policy.load(runtime=...)`): its ONNX graph
# in onnxruntime, its serialised jax.export program, or the network rebuilt from its parameters and jit-compiled.
RUNTIMES = ("onnx", "jax.export", "jit")
