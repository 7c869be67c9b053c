"""Plain numpy reference steps of every law, equation by equation (``controllers.md``), written
independently of the package's numba kernels, and the test that the kernels equal them."""
