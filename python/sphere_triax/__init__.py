"""sphere-triax: finite-strain elastoplastic FEM of a sphere under confined compression.

Units everywhere: mm, N, MPa (= N/mm^2), s.
Modules, in import order: scene (input) -> mesh, material, contact -> solver -> stepping
-> output -> simulation -> cli; analysis/ is pure numpy and imports none of them.
"""

__version__ = "0.1.0"
