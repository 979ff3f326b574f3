"""Pure tensor ops (no state, no config). Each fast path has a slow float64 reference beside it."""

from .optics import aperture_diameter_from_f_number as aperture_diameter_from_f_number
from .optics import aperture_diameter_from_K as aperture_diameter_from_K
from .optics import aperture_K_from_lens as aperture_K_from_lens
from .optics import coc_diameter_approx as coc_diameter_approx
from .optics import coc_diameter_exact as coc_diameter_exact
from .optics import defocus_radius as defocus_radius
from .optics import f_number_from_aperture_diameter as f_number_from_aperture_diameter
from .optics import polygon_aperture_factor as polygon_aperture_factor
from .scatter import scatter_defocus as scatter_defocus
from .scatter import scatter_reach as scatter_reach
from .scatter_reference import scatter_defocus_reference as scatter_defocus_reference
