<?xml version="1.0" encoding="UTF-8"?>
<!-- Read by Fast DDS when regen_graph.stop.patient_services() names it (FASTRTPS_DEFAULT_PROFILES_FILE).
     "service" is the profile rmw_fastrtps gives every service's response writer: a service waits
     up to this long for a client's response reader to match before it drops the answer
     (rmw_fastrtps' default: 100 ms; ros2/rmw_fastrtps#390, #467, #704). Nothing else is set. -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
    <profiles>
        <publisher profile_name="service">
            <qos>
                <reliability>
                    <max_blocking_time>
                        <sec>2</sec>
                        <nanosec>0</nanosec>
                    </max_blocking_time>
                </reliability>
            </qos>
        </publisher>
    </profiles>
</dds>
