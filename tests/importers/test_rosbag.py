"""The ROS bag importer on the shared SLAM benchmark bag, against the CARMEN log of the same run."""
from pathlib import Path

import numpy as np
import pytest

from h4lo.errors import H4loError
from h4lo.importers.carmen import CarmenImporter, CarmenParams
from h4lo.importers.rosbag import RosbagImporter, RosbagParams
from h4lo.testing import check_importer



def test_rosbag_import_matches_the_carmen_log(datasets_dir: Path, clf_slice: Path, tmp_path: Path):
    bag = datasets_dir / "slam-2d" / "mit-csail.orig.bag"
    session = check_importer(RosbagImporter(), bag, tmp_path / "bag")
    scans = session.read_scans()
    assert len(scans) == 1988
    assert session.has_stream("odometry")
    ref = CarmenImporter().import_session(clf_slice, tmp_path / "clf", CarmenParams()).read_scans()
    np.testing.assert_allclose(scans.t[: len(ref)], ref.t, atol=1e-6)
    np.testing.assert_allclose(scans.range[: ref.offsets[-1]], ref.range, atol=1e-4)


def test_rosbag_topic_choice_and_a_bag_without_scans(datasets_dir: Path, tmp_path: Path):
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    bag = datasets_dir / "slam-2d" / "mit-csail.orig.bag"
    with pytest.raises(H4loError, match="no topic /laser"):
        RosbagImporter().import_session(bag, tmp_path / "a", RosbagParams(scan_topic="/laser"))
    with pytest.raises(H4loError, match="topic /odom is nav_msgs/msg/Odometry, expected sensor_msgs/msg/LaserScan"):
        RosbagImporter().import_session(bag, tmp_path / "b", RosbagParams(scan_topic="/odom"))
    store = get_typestore(Stores.ROS1_NOETIC)
    string = store.types["std_msgs/msg/String"]
    chatter = tmp_path / "chatter.bag"
    with Writer(chatter) as writer:
        conn = writer.add_connection("/chatter", string.__msgtype__, typestore=store)
        writer.write(conn, 1000, store.serialize_ros1(string(data="hello"), string.__msgtype__))
    with pytest.raises(H4loError, match=r"chatter.bag: no sensor_msgs/LaserScan topic \(topics: /chatter"):
        RosbagImporter().import_session(chatter, tmp_path / "c", RosbagParams())
    assert not (tmp_path / "c").exists()
