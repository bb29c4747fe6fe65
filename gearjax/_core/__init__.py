"""The bottom layer: the model's parameters and checks (`model`, `gearpair`, `pitch`,
`validate`), the exact engine (`engine`), and the runtime it needs (`background` threads,
`distributed` Dask helpers). Imports nothing else of gearjax.
"""
