"""Console entry points of fo_robot_sim that need no ROS: ``fo-urdf``."""
from __future__ import annotations

import argparse
import sys


def urdf_main(argv=None):
    """``fo-urdf [--yaml FILE] [--name NAME] [--no-visuals] [-o OUT]``: print the arm's URDF
    (default: the RX-60 surrogate), e.g. for ``robot_state_publisher``'s robot_description."""
    parser = argparse.ArgumentParser(
        prog='fo-urdf',
        description='Print the URDF of an fo_robot_sim arm (default: the RX-60 surrogate).')
    parser.add_argument('--yaml', metavar='FILE', help='arm description (default: data/rx60.yaml)')
    parser.add_argument('--name', help='robot name in the URDF (default: the YAML name)')
    parser.add_argument('--no-visuals', action='store_true', help='omit the cylinder visuals')
    parser.add_argument('-o', '--output', metavar='OUT', help='write to OUT instead of stdout')
    args = parser.parse_args(argv)
    from .model import Arm
    try:
        arm = Arm.from_yaml(args.yaml) if args.yaml else Arm.rx60()
    except ValueError as exc:
        print('fo-urdf: error: %s' % exc, file=sys.stderr)
        return 2
    text = arm.urdf(name=args.name, visuals=not args.no_visuals)
    if args.output:
        with open(args.output, 'w') as f:
            f.write(text)
    else:
        sys.stdout.write(text)
    return 0


if __name__ == '__main__':
    sys.exit(urdf_main())
