<!-- RSI ethernet configuration for linetrack: axis corrections, one datagram each way per
     interpolation cycle. Copy to C:\KRC\ROBOTER\Config\User\Common\SensorInterface\ on the
     controller, set IP_NUMBER to the cabinet PC's address on the RSI network, and point
     robot.rsi.config_file at the same file: linetrack builds its packet scanner and its reply
     from it, so the two sides cannot disagree about a tag.
     HOLDON="1" on AK: a late reply keeps the last correction. With RSI_ON(#ABSOLUTE) that holds
     the arm where the last correction put it (HOLDON="0" would reset the correction to zero and
     throw the arm back towards the pose at RSI_ON). For RSI_ON(#RELATIVE) use
     linetrack_axis_corrections_relative.xml (HOLDON="0": HOLDON="1" would repeat the last
     increment after a late reply and keep the arm moving; linetrack refuses it, docs/rsi.md). -->
<ROOT>
  <CONFIG>
    <IP_NUMBER>192.168.1.50</IP_NUMBER>
    <PORT>49152</PORT>
    <SENTYPE>LineTrack</SENTYPE>
    <ONLYSEND>FALSE</ONLYSEND>
  </CONFIG>
  <SEND>
    <ELEMENTS>
      <ELEMENT TAG="DEF_RIst" TYPE="DOUBLE" INDX="INTERNAL" />
      <ELEMENT TAG="DEF_AIPos" TYPE="DOUBLE" INDX="INTERNAL" />
      <ELEMENT TAG="DEF_ASPos" TYPE="DOUBLE" INDX="INTERNAL" />
      <ELEMENT TAG="DEF_Delay" TYPE="LONG" INDX="INTERNAL" />
    </ELEMENTS>
  </SEND>
  <RECEIVE>
    <ELEMENTS>
      <ELEMENT TAG="AK.A1" TYPE="DOUBLE" INDX="1" HOLDON="1" />
      <ELEMENT TAG="AK.A2" TYPE="DOUBLE" INDX="2" HOLDON="1" />
      <ELEMENT TAG="AK.A3" TYPE="DOUBLE" INDX="3" HOLDON="1" />
      <ELEMENT TAG="AK.A4" TYPE="DOUBLE" INDX="4" HOLDON="1" />
      <ELEMENT TAG="AK.A5" TYPE="DOUBLE" INDX="5" HOLDON="1" />
      <ELEMENT TAG="AK.A6" TYPE="DOUBLE" INDX="6" HOLDON="1" />
      <ELEMENT TAG="Stop" TYPE="BOOL" INDX="7" HOLDON="0" />
    </ELEMENTS>
  </RECEIVE>
</ROOT>
