<?xml version="1.0" encoding="UTF-8" ?>
<!-- cnn_fct_tracker: Fast DDS's own transports (shared memory, then UDPv4 on every interface, as its built-in
     default), with a shared-memory segment of 8 MB instead of 512 KB. A message larger than the segment (a
     640 x 480 bgr8 image is 900 KB) goes as UDP fragments instead: 14 ms a hop on the machine of
     docs/realtime.md against 4 ms through shared memory. Discovery is untouched (ROS_AUTOMATIC_DISCOVERY_RANGE
     still decides who is found). Used when neither FASTRTPS_DEFAULT_PROFILES_FILE nor FASTDDS_DEFAULT_PROFILES_FILE
     is set (cnn_fct_tracker/dds.py); CNN_FCT_DDS_PROFILE=off leaves Fast DDS's defaults. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>cnn_fct_shm</transport_id>
      <type>SHM</type>
      <segment_size>8388608</segment_size>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>cnn_fct_udp</transport_id>
      <type>UDPv4</type>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="cnn_fct_large_images" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>cnn_fct_shm</transport_id>
        <transport_id>cnn_fct_udp</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
