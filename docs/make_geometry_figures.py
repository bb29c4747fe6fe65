"""The figure of docs/geometry.md: python docs/make_geometry_figures.py"""

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

import gearjax as gj  # noqa: E402

out = Path(__file__).parent / "figures"
g = gj.GearGeometry(module=2e-3, teeth=(21, 26), face_width=0.02, bore=(0.010, 0.012))
ax = gj.plot.mesh_stiffness(g)
ax.set_title("21/26 teeth, m = 2 mm, b = 20 mm, α = 20°: potential-energy mesh stiffness")
plt.savefig(out / "geometry_stiffness.png", dpi=110)
