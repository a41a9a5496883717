"""The default robot's derived data shipped in the package (``elmp/derived``, see
:mod:`elmp.cache`): rebuild it after a change to the meshes, the sphere fit, the self-pair
sampling or the surface sampling alters their cache keys (``tests/test_cache.py`` fails until then)::

    python -m elmp.robot.shipped
"""

from __future__ import annotations

import os

from elmp import cache


def refresh_packaged() -> list[str]:
    """Build the default robot's shipped entries in a fresh folder and copy them into the package
    (run after a change to the meshes, the sphere fit or the self-pair sampling): -> the files."""
    import glob
    import shutil
    import tempfile

    old = os.environ.get("ELMP_CACHE")
    tmp = tempfile.mkdtemp()
    os.environ["ELMP_CACHE"] = tmp
    try:
        from elmp.robot.description import default_robot
        from elmp.robot.mesh_checker import MeshCollisionChecker
        from elmp.robot.spheres import link_hulls, sphere_model

        shipped, cache.PACKAGED = cache.PACKAGED, os.path.join(tmp, "none")  # build, never read the shipped ones
        try:
            robot = default_robot()
            link_hulls.cache_clear()
            sphere_model.cache_clear()
            link_hulls(robot)
            sphere_model(robot)
            MeshCollisionChecker(robot)
            from elmp.robot import surface

            surface._DENSE.clear()
            surface._dense_samples(robot, robot.collision_links, surface.DENSE_PER_LINK, 0)
        finally:
            cache.PACKAGED = shipped
        os.makedirs(cache.PACKAGED, exist_ok=True)
        for pat in cache.PACKAGED_PATTERNS:
            for f in glob.glob(os.path.join(cache.PACKAGED, pat)):
                os.remove(f)
        out = []
        for pat in cache.PACKAGED_PATTERNS:
            for f in sorted(glob.glob(os.path.join(tmp, pat))):
                shutil.copy(f, cache.PACKAGED)
                out.append(os.path.join(cache.PACKAGED, os.path.basename(f)))
        return out
    finally:
        if old is None:
            os.environ.pop("ELMP_CACHE", None)
        else:
            os.environ["ELMP_CACHE"] = old
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    import sys

    if sys.argv[1:]:
        sys.exit("usage: python -m elmp.robot.shipped   (rewrites the default robot's shipped cache entries)")
    for f in refresh_packaged():
        print(f)
