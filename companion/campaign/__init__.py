"""`companion campaign`: Monte Carlo sweeps of field conditions x position laws, on Dask."""
